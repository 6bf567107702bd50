// pmd::Client: the C++ client of pmdd's API (protocol/SPEC.md), synchronous
// calls over the generated pmd.v1 stubs.
//
//   pmd::ConnectOptions o;
//   o.target = "unix:/var/lib/pmdd/pmdd.sock";
//   auto c = pmd::Client::connect(o);
//   if (!c) { std::cerr << c.error().describe() << "\n"; return 1; }
//   pmd::StartOptions s;
//   s.wafer_id = "W1";
//   auto m = (*c)->start(s);
//   auto done = (*c)->wait(m->id());
//   auto height = (*c)->fetch_map(done->id(), "height");
//
// Errors are values: every call returns a Result<T> holding either the
// answer or an RpcError (the gRPC status code and, when pmdd sent one, the
// numbered fault of docs/errors.md with its field, reason and action). No
// exception leaves this API (std::bad_alloc included: it becomes an
// RpcError of code RESOURCE_EXHAUSTED).
//
// Records are the generated pmd.v1 messages (pmd/v1/*.pb.h, installed with
// the SDK): their fields are the contract of the .proto files.
//
// Threads: a Client may be used from several threads at once (gRPC's
// channel and stubs are thread-safe); callbacks run on the calling thread.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "pmd/v1/calibration.pb.h"
#include "pmd/v1/config.pb.h"
#include "pmd/v1/measurements.pb.h"
#include "pmd/v1/recipes.pb.h"
#include "pmd/v1/tool.pb.h"

namespace pmd {

// The SDK's version (the project's), independent of the API's
// (GetInfo.api_major / api_minor).
const char* sdk_version();

// What went wrong in a call.
struct RpcError {
  // grpc::StatusCode as a number (0 OK .. 16 UNAUTHENTICATED).
  int grpc_code = 2;  // UNKNOWN
  // The status message, or the SDK's own text for errors made client-side.
  std::string message;
  // From pmd.v1.ErrorDetail when the status carried one (SPEC.md "Errors");
  // fault_code 0 for an API-level error or none.
  bool has_detail = false;
  std::uint32_t fault_code = 0;
  std::string fault_name, field, reason, action;

  // One line for a person: "401 recipe_invalid: recipe.fringes.steps:
  // must be 3 .. 64, got 2 (fix the field the message names)"; the status
  // message when no detail came.
  std::string describe() const;
  // gRPC's name of the code ("NOT_FOUND").
  const char* code_name() const;
  // A transport failure, not a refusal by pmdd: UNAVAILABLE without detail
  // (a 2xx hardware fault is UNAVAILABLE too, but with a detail).
  bool connection_lost() const { return grpc_code == 14 && !has_detail; }
  bool auth_failed() const { return grpc_code == 16 || grpc_code == 7; }
};

// A value or an RpcError.
template <class T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::in_place_index<0>, std::move(value)) {}       // NOLINT: implicit by design
  Result(RpcError error) : v_(std::in_place_index<1>, std::move(error)) {}  // NOLINT: implicit by design
  bool ok() const { return v_.index() == 0; }
  explicit operator bool() const { return ok(); }
  T& value() & { return std::get<0>(v_); }
  const T& value() const& { return std::get<0>(v_); }
  T&& value() && { return std::get<0>(std::move(v_)); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  const RpcError& error() const { return std::get<1>(v_); }

 private:
  std::variant<T, RpcError> v_;
};

// Success or an RpcError.
template <>
class [[nodiscard]] Result<void> {
 public:
  Result() = default;
  Result(RpcError error) : error_(std::move(error)) {}  // NOLINT: implicit by design
  bool ok() const { return !error_; }
  explicit operator bool() const { return ok(); }
  const RpcError& error() const { return *error_; }

 private:
  std::optional<RpcError> error_;
};

// The default target: PMDD_SOCKET when set (a path or a gRPC target),
// else unix:/var/lib/pmdd/pmdd.sock.
std::string default_target();

struct ConnectOptions {
  // "unix:/var/lib/pmdd/pmdd.sock", "unix:///abs/path", "127.0.0.1:50051";
  // a bare path (starting with '/') is taken as a Unix socket. Empty:
  // default_target().
  std::string target;
  // The bearer token. Empty: read from tokens_file.
  std::string token;
  // `ROLE TOKEN` per line ('#' comments), as pmdd writes it. Empty: the
  // tokens file beside a Unix socket (<socket dir>/tokens); for a TCP
  // target none (give token). A file named here must be readable; the
  // default one may be missing (then only GetInfo works).
  std::string tokens_file;
  // "viewer", "operator", "engineer" or "admin": the token of that role
  // from the file (an error when absent). Empty: the highest in the file.
  std::string role;
  // Deadline of every unary call (SPEC.md "Deadlines": 10 s).
  std::chrono::milliseconds call_timeout{10000};
  // How long connect() waits for the channel and GetInfo.
  std::chrono::milliseconds connect_timeout{5000};
  // Fetches: chunk size asked (0: the daemon's default), attempts after a
  // lost stream or a bad chunk before giving up.
  std::uint32_t chunk_bytes = 0;
  int fetch_retries = 5;
  // A watch or fetch whose stream was lost waits at most this long for
  // pmdd to answer again before it gives up with UNAVAILABLE (a restart
  // of pmdd takes seconds; a daemon that is gone must not hang the caller).
  std::chrono::milliseconds reconnect_timeout{30000};
  // TLS, for a TCP listener that has it (docs/api.md "TLS"; pmdd's log
  // says "API on HOST:PORT (port N, TLS)"). Both empty: no TLS. At most one:
  // tls_cert_file: a PEM file whose certificates alone are trusted: the
  //   tool's <state-dir>/tls/cert.pem copied from it, or for a site's own
  //   certificate the CA that issued it;
  // tls_fingerprint: the SHA-256 of the tool's certificate as pmdd logs it
  //   ("SHA256:AB:CD:...", "AB:CD:..." or 64 hex digits): that certificate
  //   alone is accepted, whoever signed it, and its name is not checked.
  std::string tls_cert_file;
  std::string tls_fingerprint;
  // With tls_cert_file, the name the certificate must carry: pmdd's own
  // certificate carries "pmdd" (whatever address the tool has); a site's,
  // the host it was issued for (empty: the target's host).
  std::string tls_server_name = "pmdd";
};

// A start (SPEC.md "Measurements", StartRequest).
struct StartOptions {
  std::string wafer_id;
  std::string lot;
  std::uint32_t slot = 0;
  v1::MeasurementKind kind = v1::MEASUREMENT_KIND_UNSPECIFIED;  // the recipe's
  std::string recipe;                                           // empty: the simulated wafer's built-in
  std::optional<std::uint32_t> recipe_version;                  // unset: latest
  std::string request_id;                                       // makes a retry harmless (capability)
  // A repeatability study's earlier members (capability measurements.study):
  // this measurement is the study's last, its result holds the study.
  std::vector<std::int64_t> study_of;
};

// A map's uniform grid in the stage frame, mm (DESIGN.md "Maps").
struct MapGrid {
  double x0_mm = 0, y0_mm = 0, dx_mm = 1, dy_mm = 1;
  std::uint32_t nx = 0, ny = 0;
  std::size_t size() const { return std::size_t{nx} * ny; }
};

// A map's values: row j = 0 (the smallest y) first, values[j * nx + i] at
// (x0 + i dx, y0 + j dy); NaN where there is no data.
struct MapData {
  MapGrid grid;
  std::vector<float> values;
  std::string unit;  // "um", "1/m", "MPa", "rad", ...
};

// A byte object being fetched (SPEC.md "Chunked transfers"): the checked
// bytes so far. Pass the same Transfer again to resume where it stopped.
struct Transfer {
  std::string data;                // every byte here passed its chunk's CRC32C
  std::uint64_t total_size = 0;    // known after the first chunk
  std::uint32_t object_crc32c = 0;
  bool started = false;            // total_size and object_crc32c are known
  bool complete = false;           // all bytes, and the object CRC matched
  MapGrid grid;                    // FetchMap's grid and unit
  std::string unit;
};

struct FetchOptions {
  v1::MapEncoding encoding = v1::MAP_ENCODING_TIFF;
  // After each checked chunk: (bytes held, total). false stops the fetch
  // (the stream is cancelled; the call returns CANCELLED and the Transfer
  // keeps what arrived, to resume later).
  std::function<bool(std::uint64_t, std::uint64_t)> on_chunk;
  // Chunk size asked for this fetch; 0: the client's (ConnectOptions).
  std::uint32_t chunk_bytes = 0;
};

// One raw frame of FetchFrames (16-bit PNG), checked chunk by chunk and
// whole: its index among frame_count, its name ("frames/frame_000.png").
struct Frame {
  std::uint32_t index = 0, frame_count = 0;
  std::string name;
  std::string data;
};

// The raw frames being fetched: the next frame due, how many there are
// (known after the first chunk), and the checked bytes of the one under
// way. Pass the same one again to resume.
struct FramesTransfer {
  std::uint32_t next_index = 0;
  std::uint32_t frame_count = 0;
  Transfer current;
  std::string current_name;
  bool complete = false;  // every frame was passed to on_frame
};

class Client {
 public:
  // Opens the channel, waits for it (connect_timeout) and calls GetInfo.
  // Errors: UNAVAILABLE "cannot connect to <target>" when nothing answers;
  // INVALID_ARGUMENT naming "role" / "tokens_file" for a bad tokens file.
  static Result<std::unique_ptr<Client>> connect(const ConnectOptions& options);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  const std::string& target() const;
  // The role of the token in use ("" when the token was given directly).
  const std::string& role() const;
  // GetInfo as connect() read it.
  const v1::GetInfoResponse& cached_info() const;

  // Tool
  Result<v1::GetInfoResponse> info();
  Result<v1::GetStatusResponse> status();
  // The event stream until `on_event` returns false (then OK) or the
  // stream fails (UNAVAILABLE when pmdd stops). `types` empty: all.
  Result<void> watch_events(const std::function<bool(const v1::Event&)>& on_event,
                            const std::vector<v1::EventType>& types = {});

  // Recipes
  Result<std::vector<v1::RecipeSummary>> list_recipes();
  Result<v1::RecipeVersion> get_recipe(const std::string& name, std::optional<std::uint32_t> version = {});
  Result<v1::PutRecipeResponse> put_recipe(const std::string& json, std::optional<std::uint32_t> expected_latest_version = {});
  // OK with valid = false and the error when the recipe is wrong.
  Result<v1::ValidateRecipeResponse> validate_recipe(const std::string& json);
  Result<void> remove_recipe(const std::string& name);

  // Calibration (admin: upload and activate; viewer: list)
  Result<std::vector<v1::CalibrationInfo>> list_calibrations();
  // The file's bytes, sent in chunks with their CRC32C; all or nothing on
  // the daemon's side (a broken upload stores nothing: call again).
  Result<v1::UploadCalibrationResponse> upload_calibration(const std::string& bytes, const std::string& label = {},
                                                           bool activate = false);
  Result<v1::CalibrationInfo> activate_calibration(const std::string& id);
  // Measures the reference sphere on the pins with a calibration (empty
  // calibration_id: the active one) and judges it (SPEC.md "Verify"): a
  // whole measurement, so the call waits up to `timeout`; when it gives
  // up, pmdd aborts the measurement. passed = false is an answer, not an
  // error.
  Result<v1::VerifyCalibrationResponse> verify_calibration(const v1::VerifyCalibrationRequest& request,
                                                           std::chrono::milliseconds timeout = std::chrono::minutes(15));
  // Fits a calibration from the tool's capture-only views (mirror poses)
  // and stores it, not active (SPEC.md "Fit"); answers when the fit has
  // ended (seconds to a minute), waiting up to `timeout`.
  Result<v1::FitCalibrationResponse> fit_calibration(const v1::FitCalibrationRequest& request,
                                                     std::chrono::milliseconds timeout = std::chrono::minutes(5));

  // pmdd's config file (engineer: get; admin: set). Set replaces it whole,
  // only if it still has `expected_revision` (non-empty), or only checks it
  // (validate_only); its answer names the keys that need a restart.
  Result<v1::GetConfigResponse> get_config();
  Result<v1::SetConfigResponse> set_config(const std::string& json, const std::string& expected_revision = {}, bool validate_only = false);

  // Measurements
  // The accepted (running) record.
  Result<v1::Measurement> start(const StartOptions& options);
  // A stored measurement's raw frames processed again (SPEC.md
  // "Reprocess"): the accepted (running) record of the new measurement.
  // recipe empty: the one it ran with; version unset: the latest.
  Result<v1::Measurement> reprocess(std::int64_t id, const std::string& recipe = {}, std::optional<std::uint32_t> version = {});
  // Follows measurement `id` until it ends and returns its final record;
  // `on_progress` sees every message (false: stop watching, CANCELLED).
  // A lost stream is watched again (fetch_retries times).
  Result<v1::Measurement> watch(std::int64_t id, const std::function<bool(const v1::MeasurementProgress&)>& on_progress);
  // watch() without a callback, at most `timeout` (DEADLINE_EXCEEDED).
  Result<v1::Measurement> wait(std::int64_t id, std::chrono::milliseconds timeout = std::chrono::minutes(10));
  Result<v1::AbortResponse> abort(std::int64_t id = 0);
  Result<v1::ToolState> reset_error();
  Result<v1::Measurement> get(std::int64_t id);
  // Every record matching `filter`, newest first, all pages (at most
  // `max_records` when > 0).
  Result<std::vector<v1::Measurement>> list(const v1::MeasurementFilter& filter = {}, std::size_t max_records = 0);
  Result<v1::GetSummaryResponse> summary(std::int64_t id);

  // One map's values (RAW_F32LE), checked chunk by chunk and end to end.
  Result<MapData> fetch_map(std::int64_t id, const std::string& name);
  // One map as stored (the float32 TIFF, byte for byte) or encoded as asked.
  Result<std::string> fetch_map_bytes(std::int64_t id, const std::string& name,
                                      v1::MapEncoding encoding = v1::MAP_ENCODING_TIFF);
  // The resumable step under both: continues `transfer` from its checked
  // bytes until complete, retrying a lost stream or a bad chunk from the
  // verified offset up to fetch_retries times. On an error `transfer`
  // keeps what was checked; calling again resumes.
  Result<void> fetch_map_into(std::int64_t id, const std::string& name, Transfer& transfer, const FetchOptions& options = {});
  // The measurement's kept raw frames from transfer.next_index on, each
  // passed to `on_frame` once it is whole and checked (false: stop, with
  // CANCELLED; the transfer resumes at the next frame). A lost or expired
  // stream resumes from the frame and byte held, fetch_retries times in a
  // row without progress. FAILED_PRECONDITION (409) when the recipe kept
  // no frames. chunk_bytes 0: the client's.
  Result<void> fetch_frames(std::int64_t id, FramesTransfer& transfer, const std::function<bool(const Frame&)>& on_frame,
                            std::uint32_t chunk_bytes = 0);

  struct Impl;

 private:
  explicit Client(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// "ready", "capturing", ... (the ToolState without its prefix, lower case);
// "unknown(N)" for a number this SDK does not know (a newer daemon).
std::string to_string(v1::ToolState state);
std::string to_string(v1::MeasurementState state);
std::string to_string(v1::MeasurementKind kind);
std::string to_string(v1::Judgement judgement);
std::string to_string(v1::EventType type);
// "single" | "pre" | "post" -> the kind; nothing otherwise.
std::optional<v1::MeasurementKind> kind_from_string(const std::string& text);
// A map of RAW_F32LE bytes: false when the size does not fit the grid.
bool decode_raw_f32le(const std::string& bytes, MapData& out);

}  // namespace pmd
