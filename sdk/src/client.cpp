// pmd::Client over the generated stubs: deadlines, tokens, the error model
// and resumable, CRC-checked fetches (protocol/SPEC.md).
#include "pmd/client.hpp"

#include <algorithm>
#include <bit>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <new>
#include <sstream>
#include <thread>

#include <grpcpp/grpcpp.h>
#include <grpcpp/security/tls_credentials_options.h>

#include "pmd/protocol/api.hpp"
#include "pmd/protocol/crc32c.hpp"
#include "pmd/protocol/errors.hpp"
#include "pmd/v1/calibration.grpc.pb.h"
#include "pmd/v1/config.grpc.pb.h"
#include "pmd/v1/measurements.grpc.pb.h"
#include "pmd/v1/recipes.grpc.pb.h"
#include "pmd/v1/tool.grpc.pb.h"
#include "tls_pin.hpp"

#ifndef PMD_SDK_VERSION_STRING
#define PMD_SDK_VERSION_STRING "0.0.0"
#endif

namespace pmd {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::system_clock;

constexpr const char* kRoles[] = {"viewer", "operator", "engineer", "admin"};

RpcError client_error(grpc::StatusCode code, std::string message, std::string field = {}) {
  RpcError e;
  e.grpc_code = static_cast<int>(code);
  e.message = std::move(message);
  e.field = std::move(field);
  e.reason = e.message;
  return e;
}

RpcError from_status(const grpc::Status& st) {
  RpcError e;
  e.grpc_code = static_cast<int>(st.error_code());
  e.message = st.error_message();
  if (auto d = protocol::error_detail(st)) {
    e.has_detail = true;
    e.fault_code = d->code();
    e.fault_name = d->name();
    e.field = d->field();
    e.reason = d->reason();
    e.action = d->action();
  }
  return e;
}

// Runs `f` (returning a Result) and turns an escaping exception into an
// RpcError: none crosses the API.
template <class F>
auto guarded(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::bad_alloc&) {
    return client_error(grpc::StatusCode::RESOURCE_EXHAUSTED, "out of memory");
  } catch (const std::exception& x) {
    return client_error(grpc::StatusCode::INTERNAL, std::string("pmd sdk: ") + x.what());
  } catch (...) {
    return client_error(grpc::StatusCode::INTERNAL, "pmd sdk: unknown exception");
  }
}

// "unix:/p", "unix:///p", "/p" -> "/p"; a TCP target -> "".
std::string socket_path(const std::string& target) {
  if (target.rfind("unix://", 0) == 0) return target.substr(7);
  if (target.rfind("unix:", 0) == 0) return target.substr(5);
  if (!target.empty() && target[0] == '/') return target;
  return {};
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return {};
  const auto e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

struct TokenChoice {
  std::string token, role;
};

// The tokens file: `ROLE TOKEN` per line, '#' comments and blank lines.
Result<TokenChoice> read_tokens(const std::string& path, const std::string& role) {
  std::ifstream in(path);
  if (!in)
    return client_error(grpc::StatusCode::INVALID_ARGUMENT,
                        "cannot read the tokens file " + path + " (" + std::strerror(errno) + ")", "tokens_file");
  std::vector<std::pair<std::string, std::string>> found;
  std::string line;
  while (std::getline(in, line)) {
    line = trim(line);
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string r, t;
    ls >> r >> t;
    if (!t.empty()) found.emplace_back(r, t);
  }
  if (!role.empty()) {
    if (std::find(std::begin(kRoles), std::end(kRoles), role) == std::end(kRoles))
      return client_error(grpc::StatusCode::INVALID_ARGUMENT,
                          "unknown role \"" + role + "\" (viewer, operator, engineer, admin)", "role");
    for (const auto& [r, t] : found)
      if (r == role) return TokenChoice{t, r};
    return client_error(grpc::StatusCode::INVALID_ARGUMENT, "the tokens file " + path + " has no " + role + " token", "role");
  }
  for (int k = 3; k >= 0; --k)
    for (const auto& [r, t] : found)
      if (r == kRoles[k]) return TokenChoice{t, r};
  return client_error(grpc::StatusCode::INVALID_ARGUMENT, "the tokens file " + path + " holds no token", "tokens_file");
}

void set_grid(const v1::Grid& g, MapGrid& out) {
  out.x0_mm = g.x0_mm();
  out.y0_mm = g.y0_mm();
  out.dx_mm = g.dx_mm();
  out.dy_mm = g.dy_mm();
  out.nx = g.nx();
  out.ny = g.ny();
}

template <class E>
std::string enum_name(const std::string& full, const char* prefix, int number) {
  if (full.empty()) return "unknown(" + std::to_string(number) + ")";
  std::string s = full.substr(std::strlen(prefix));
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Why a channel did not come up, for the message: gRPC keeps the last
// failure (a refused connection, a TLS handshake's reason) and gives it to a
// call that does not wait for the channel.
std::string why_not_connected(const std::shared_ptr<grpc::Channel>& channel, bool tls, bool tcp) {
  std::string hint = tls ? "does it serve TLS, and is the certificate pinned the tool's?"
                         : "is pmdd running, and may this user open its socket?";
  if (tcp && !tls) hint += " A TLS listener needs tls_cert_file or tls_fingerprint";
  auto stub = v1::Tool::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(Clock::now() + std::chrono::milliseconds(500));
  v1::GetInfoResponse info;
  const grpc::Status st = stub->GetInfo(&ctx, v1::GetInfoRequest(), &info);
  if (st.ok() || st.error_message().empty()) return hint;
  return hint + "; " + st.error_message();
}

// The channel's credentials from the TLS options: none, the certificate
// file as the only roots, or the fingerprint as the only check.
Result<std::shared_ptr<grpc::ChannelCredentials>> channel_credentials(const ConnectOptions& o, grpc::ChannelArguments* args) {
  if (!o.tls_cert_file.empty() && !o.tls_fingerprint.empty())
    return client_error(grpc::StatusCode::INVALID_ARGUMENT, "give tls_cert_file or tls_fingerprint, not both", "tls_fingerprint");
  if (!o.tls_fingerprint.empty()) {
    std::string hex = detail::normalize_fingerprint(o.tls_fingerprint);
    if (hex.empty())
      return client_error(grpc::StatusCode::INVALID_ARGUMENT,
                          "\"" + o.tls_fingerprint + "\" is not a SHA-256 fingerprint (SHA256:AB:CD:... of 32 bytes, as pmdd logs it)",
                          "tls_fingerprint");
    grpc::experimental::TlsChannelCredentialsOptions tls;
    // No chain to check: a self-signed certificate has no issuer to trust.
    // The hash of the certificate whose key the handshake proved the
    // server holds is the whole check, its names included.
    tls.set_verify_server_certs(false);
    tls.set_check_call_host(false);
    tls.set_certificate_verifier(detail::fingerprint_verifier(std::move(hex)));
    return grpc::experimental::TlsCredentials(tls);
  }
  if (!o.tls_cert_file.empty()) {
    std::ifstream in(o.tls_cert_file, std::ios::binary);
    if (!in)
      return client_error(grpc::StatusCode::INVALID_ARGUMENT, "cannot read " + o.tls_cert_file + " (" + std::strerror(errno) + ")",
                          "tls_cert_file");
    std::stringstream pem;
    pem << in.rdbuf();
    if (detail::pem_certificate_sha256(pem.str()).empty())
      return client_error(grpc::StatusCode::INVALID_ARGUMENT, o.tls_cert_file + " holds no PEM certificate", "tls_cert_file");
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = pem.str();
    if (!o.tls_server_name.empty()) args->SetSslTargetNameOverride(o.tls_server_name);
    return grpc::SslCredentials(ssl);
  }
  return grpc::InsecureChannelCredentials();
}

}  // namespace

const char* sdk_version() { return PMD_SDK_VERSION_STRING; }

std::string RpcError::describe() const {
  std::string s;
  if (has_detail) {
    v1::ErrorDetail d;
    d.set_code(fault_code);
    d.set_name(fault_name);
    d.set_field(field);
    d.set_reason(reason);
    s = protocol::describe(d);
    if (s.empty()) s = message;
    if (!action.empty()) s += " (" + action + ")";
    return s;
  }
  s = message.empty() ? std::string(code_name()) : message;
  return s;
}

const char* RpcError::code_name() const {
  static const char* const names[] = {"OK",           "CANCELLED",          "UNKNOWN",        "INVALID_ARGUMENT",
                                      "DEADLINE_EXCEEDED", "NOT_FOUND",      "ALREADY_EXISTS", "PERMISSION_DENIED",
                                      "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION", "ABORTED",  "OUT_OF_RANGE",
                                      "UNIMPLEMENTED", "INTERNAL",          "UNAVAILABLE",    "DATA_LOSS",
                                      "UNAUTHENTICATED"};
  if (grpc_code < 0 || grpc_code > 16) return "UNKNOWN";
  return names[grpc_code];
}

std::string default_target() {
  const char* env = std::getenv("PMDD_SOCKET");
  if (env != nullptr && *env != 0) {
    const std::string s = env;
    return s[0] == '/' ? "unix:" + s : s;
  }
  return "unix:/var/lib/pmdd/pmdd.sock";
}

struct Client::Impl {
  ConnectOptions options;
  std::string target, role, token_note;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::Tool::Stub> tool;
  std::unique_ptr<v1::Recipes::Stub> recipes;
  std::unique_ptr<v1::Measurements::Stub> measurements;
  std::unique_ptr<v1::Calibration::Stub> calibration;
  std::unique_ptr<v1::Config::Stub> config;
  v1::GetInfoResponse info;

  // Deadline and token of one call. `timeout` zero: no deadline.
  void prepare(grpc::ClientContext& ctx, std::chrono::milliseconds timeout) const {
    if (timeout.count() > 0) ctx.set_deadline(Clock::now() + timeout);
    if (!options.token.empty()) ctx.AddMetadata("authorization", "Bearer " + options.token);
  }
  void prepare(grpc::ClientContext& ctx) const { prepare(ctx, options.call_timeout); }

  RpcError error(const grpc::Status& st) const {
    RpcError e = from_status(st);
    if (e.grpc_code == grpc::StatusCode::UNAUTHENTICATED && !token_note.empty()) e.message += " (" + token_note + ")";
    if (e.grpc_code == grpc::StatusCode::UNAVAILABLE && !e.has_detail) e.message = "cannot reach pmdd at " + target + ": " + e.message;
    return e;
  }

  template <class Resp, class Req, class Call>
  Result<Resp> unary(const Req& req, Call call) const {
    return guarded([&]() -> Result<Resp> {
      grpc::ClientContext ctx;
      prepare(ctx);
      Resp resp;
      const grpc::Status st = call(&ctx, req, &resp);
      if (!st.ok()) return error(st);
      return resp;
    });
  }
};

Client::Client(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Client::~Client() = default;
const std::string& Client::target() const { return impl_->target; }
const std::string& Client::role() const { return impl_->role; }
const v1::GetInfoResponse& Client::cached_info() const { return impl_->info; }

Result<std::unique_ptr<Client>> Client::connect(const ConnectOptions& options) {
  return guarded([&]() -> Result<std::unique_ptr<Client>> {
    auto impl = std::make_unique<Impl>();
    impl->options = options;
    std::string target = options.target.empty() ? default_target() : options.target;
    if (!target.empty() && target[0] == '/') target = "unix:" + target;
    impl->target = target;
    const std::string sock = socket_path(target);
    if (!sock.empty() && sock.size() > 107)
      return client_error(grpc::StatusCode::INVALID_ARGUMENT, "a Unix socket path is at most 107 bytes: " + sock, "target");
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(static_cast<int>(protocol::kMaxMessageBytes));
    args.SetMaxSendMessageSize(static_cast<int>(protocol::kMaxMessageBytes));
    const bool tls = !options.tls_cert_file.empty() || !options.tls_fingerprint.empty();
    if (tls && !sock.empty())
      return client_error(grpc::StatusCode::INVALID_ARGUMENT, "TLS is for a TCP target; a Unix socket has none", "target");
    auto creds = channel_credentials(options, &args);
    if (!creds.ok()) return creds.error();
    impl->channel = grpc::CreateCustomChannel(target, *creds, args);
    if (!impl->channel) return client_error(grpc::StatusCode::INVALID_ARGUMENT, "bad target \"" + target + "\"", "target");
    if (!impl->channel->WaitForConnected(Clock::now() + options.connect_timeout))
      return client_error(grpc::StatusCode::UNAVAILABLE,
                          "cannot connect to pmdd at " + target + " (" + why_not_connected(impl->channel, tls, sock.empty()) + ")");
    // The token after the channel: with no daemon, that is what to say.
    if (options.token.empty()) {
      std::string file = options.tokens_file;
      const bool named = !file.empty();
      if (!named && !sock.empty()) file = (fs::path(sock).parent_path() / "tokens").string();
      if (!file.empty()) {
        auto t = read_tokens(file, options.role);
        if (t.ok()) {
          impl->options.token = t->token;
          impl->role = t->role;
        } else if (named || !options.role.empty()) {
          return t.error();
        } else {
          impl->token_note = "no token: " + t.error().message;
        }
      } else {
        impl->token_note = "no token given, and a TCP target has no tokens file beside it";
      }
    }

    impl->tool = v1::Tool::NewStub(impl->channel);
    impl->recipes = v1::Recipes::NewStub(impl->channel);
    impl->measurements = v1::Measurements::NewStub(impl->channel);
    impl->calibration = v1::Calibration::NewStub(impl->channel);
    impl->config = v1::Config::NewStub(impl->channel);
    grpc::ClientContext ctx;
    impl->prepare(ctx, options.connect_timeout);
    const grpc::Status st = impl->tool->GetInfo(&ctx, v1::GetInfoRequest(), &impl->info);
    if (!st.ok()) {
      RpcError e = impl->error(st);
      // A connection that was up a moment ago (gRPC shares it between
      // channels) and is gone now: the same as none at all.
      if (e.connection_lost() || e.grpc_code == grpc::StatusCode::DEADLINE_EXCEEDED)
        return client_error(grpc::StatusCode::UNAVAILABLE, "cannot connect to pmdd at " + target + " (" + st.error_message() + ")");
      return e;
    }
    if (impl->info.api_major() != protocol::kApiMajor)
      return client_error(grpc::StatusCode::FAILED_PRECONDITION,
                          "pmdd at " + target + " serves API v" + std::to_string(impl->info.api_major()) + ", this SDK speaks v" +
                              std::to_string(protocol::kApiMajor));
    return std::unique_ptr<Client>(new Client(std::move(impl)));
  });
}

Result<v1::GetInfoResponse> Client::info() {
  auto r = impl_->unary<v1::GetInfoResponse>(v1::GetInfoRequest(), [&](auto* c, const auto& q, auto* a) { return impl_->tool->GetInfo(c, q, a); });
  if (r.ok()) impl_->info = *r;
  return r;
}

Result<v1::GetStatusResponse> Client::status() {
  return impl_->unary<v1::GetStatusResponse>(v1::GetStatusRequest(),
                                             [&](auto* c, const auto& q, auto* a) { return impl_->tool->GetStatus(c, q, a); });
}

Result<void> Client::watch_events(const std::function<bool(const v1::Event&)>& on_event, const std::vector<v1::EventType>& types) {
  return guarded([&]() -> Result<void> {
    grpc::ClientContext ctx;
    impl_->prepare(ctx, std::chrono::milliseconds(0));
    v1::WatchEventsRequest req;
    for (auto t : types) req.add_types(t);
    auto reader = impl_->tool->WatchEvents(&ctx, req);
    v1::Event e;
    bool stopped = false;
    while (reader->Read(&e)) {
      if (!on_event(e)) {
        stopped = true;
        ctx.TryCancel();
        break;
      }
    }
    const grpc::Status st = reader->Finish();
    if (stopped || st.ok()) return {};
    return impl_->error(st);
  });
}

Result<std::vector<v1::RecipeSummary>> Client::list_recipes() {
  auto r = impl_->unary<v1::ListRecipesResponse>(v1::ListRecipesRequest(),
                                                 [&](auto* c, const auto& q, auto* a) { return impl_->recipes->List(c, q, a); });
  if (!r.ok()) return r.error();
  return std::vector<v1::RecipeSummary>(r->recipes().begin(), r->recipes().end());
}

Result<v1::RecipeVersion> Client::get_recipe(const std::string& name, std::optional<std::uint32_t> version) {
  v1::GetRecipeRequest req;
  req.set_name(name);
  if (version) req.set_version(*version);
  auto r = impl_->unary<v1::GetRecipeResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->recipes->Get(c, q, a); });
  if (!r.ok()) return r.error();
  return r->recipe();
}

Result<v1::PutRecipeResponse> Client::put_recipe(const std::string& json, std::optional<std::uint32_t> expected_latest_version) {
  v1::PutRecipeRequest req;
  req.set_json(json);
  if (expected_latest_version) req.set_expected_latest_version(*expected_latest_version);
  return impl_->unary<v1::PutRecipeResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->recipes->Put(c, q, a); });
}

Result<v1::ValidateRecipeResponse> Client::validate_recipe(const std::string& json) {
  v1::ValidateRecipeRequest req;
  req.set_json(json);
  return impl_->unary<v1::ValidateRecipeResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->recipes->Validate(c, q, a); });
}

Result<void> Client::remove_recipe(const std::string& name) {
  v1::DeleteRecipeRequest req;
  req.set_name(name);
  auto r = impl_->unary<v1::DeleteRecipeResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->recipes->Delete(c, q, a); });
  if (!r.ok()) return r.error();
  return {};
}

Result<v1::GetConfigResponse> Client::get_config() {
  return impl_->unary<v1::GetConfigResponse>(v1::GetConfigRequest(), [&](auto* c, const auto& q, auto* a) { return impl_->config->Get(c, q, a); });
}

Result<v1::SetConfigResponse> Client::set_config(const std::string& json, const std::string& expected_revision, bool validate_only) {
  v1::SetConfigRequest req;
  req.set_json(json);
  req.set_expected_revision(expected_revision);
  req.set_validate_only(validate_only);
  return impl_->unary<v1::SetConfigResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->config->Set(c, q, a); });
}

Result<v1::Measurement> Client::start(const StartOptions& o) {
  v1::StartRequest req;
  req.set_wafer_id(o.wafer_id);
  req.set_lot(o.lot);
  req.set_slot(o.slot);
  req.set_kind(o.kind);
  req.set_recipe_name(o.recipe);
  if (o.recipe_version) req.set_recipe_version(*o.recipe_version);
  req.set_request_id(o.request_id);
  for (std::int64_t id : o.study_of) req.add_study_of(id);
  auto r = impl_->unary<v1::StartResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->measurements->Start(c, q, a); });
  if (!r.ok()) return r.error();
  return r->measurement();
}

Result<std::vector<v1::CalibrationInfo>> Client::list_calibrations() {
  auto r = impl_->unary<v1::ListCalibrationsResponse>(v1::ListCalibrationsRequest(),
                                                      [&](auto* c, const auto& q, auto* a) { return impl_->calibration->List(c, q, a); });
  if (!r.ok()) return r.error();
  return std::vector<v1::CalibrationInfo>(r->calibrations().begin(), r->calibrations().end());
}

Result<v1::UploadCalibrationResponse> Client::upload_calibration(const std::string& bytes, const std::string& label, bool activate) {
  return guarded([&]() -> Result<v1::UploadCalibrationResponse> {
    grpc::ClientContext ctx;
    // The file's size over a slow link, at least the call timeout.
    impl_->prepare(ctx, std::max(impl_->options.call_timeout, std::chrono::milliseconds(120000)));
    v1::UploadCalibrationResponse resp;
    auto writer = impl_->calibration->Upload(&ctx, &resp);
    const std::uint32_t total = protocol::crc32c(bytes);
    v1::UploadCalibrationRequest req;
    auto* h = req.mutable_header();
    h->set_label(label);
    h->set_total_size(bytes.size());
    h->set_crc32c(total);
    h->set_activate(activate);
    bool sent = writer->Write(req);
    constexpr std::size_t kChunk = std::size_t{1} << 20;
    for (std::size_t off = 0; sent && off < bytes.size(); off += kChunk) {
      const std::string piece = bytes.substr(off, kChunk);
      v1::UploadCalibrationRequest c;
      auto* ch = c.mutable_chunk();
      ch->set_offset(off);
      ch->set_total_size(bytes.size());
      ch->set_data(piece);
      ch->set_crc32c(protocol::crc32c(piece));
      ch->set_object_crc32c(total);
      ch->set_last(off + piece.size() == bytes.size());
      sent = writer->Write(c);
    }
    writer->WritesDone();
    const grpc::Status st = writer->Finish();
    if (!st.ok()) return impl_->error(st);
    return resp;
  });
}

Result<v1::CalibrationInfo> Client::activate_calibration(const std::string& id) {
  v1::ActivateCalibrationRequest req;
  req.set_id(id);
  auto r = impl_->unary<v1::ActivateCalibrationResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->calibration->Activate(c, q, a); });
  if (!r.ok()) return r.error();
  return r->calibration();
}

Result<v1::VerifyCalibrationResponse> Client::verify_calibration(const v1::VerifyCalibrationRequest& request,
                                                                 std::chrono::milliseconds timeout) {
  return guarded([&]() -> Result<v1::VerifyCalibrationResponse> {
    grpc::ClientContext ctx;
    impl_->prepare(ctx, timeout);
    v1::VerifyCalibrationResponse resp;
    const grpc::Status st = impl_->calibration->Verify(&ctx, request, &resp);
    if (!st.ok()) return impl_->error(st);
    return resp;
  });
}

Result<v1::FitCalibrationResponse> Client::fit_calibration(const v1::FitCalibrationRequest& request, std::chrono::milliseconds timeout) {
  return guarded([&]() -> Result<v1::FitCalibrationResponse> {
    grpc::ClientContext ctx;
    impl_->prepare(ctx, timeout);
    v1::FitCalibrationResponse resp;
    const grpc::Status st = impl_->calibration->Fit(&ctx, request, &resp);
    if (!st.ok()) return impl_->error(st);
    return resp;
  });
}

Result<v1::Measurement> Client::reprocess(std::int64_t id, const std::string& recipe, std::optional<std::uint32_t> version) {
  v1::ReprocessRequest req;
  req.set_id(id);
  req.set_recipe_name(recipe);
  if (version) req.set_recipe_version(*version);
  auto r = impl_->unary<v1::ReprocessResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->measurements->Reprocess(c, q, a); });
  if (!r.ok()) return r.error();
  return r->measurement();
}

namespace {

// One measurement followed until it ends; `deadline` max(): none.
Result<v1::Measurement> follow(Client::Impl& impl, std::int64_t id, const std::function<bool(const v1::MeasurementProgress&)>& cb,
                               Clock::time_point deadline) {
  return guarded([&]() -> Result<v1::Measurement> {
    for (int attempt = 0;; ++attempt) {
      // A retry first waits, bounded, for the daemon to be back: with no
      // deadline of its own a watch would otherwise wait for ever.
      if (attempt > 0) {
        const Clock::time_point back_by = Clock::now() + impl.options.reconnect_timeout;
        if (!impl.channel->WaitForConnected(std::min(deadline, back_by)))
          return deadline < back_by
                     ? client_error(grpc::StatusCode::DEADLINE_EXCEEDED, "measurement " + std::to_string(id) + " did not end in time")
                     : client_error(grpc::StatusCode::UNAVAILABLE,
                                    "lost pmdd while watching measurement " + std::to_string(id) + ", and it did not answer again within " +
                                        std::to_string(impl.options.reconnect_timeout.count()) + " ms");
      }
      grpc::ClientContext ctx;
      impl.prepare(ctx, std::chrono::milliseconds(0));
      if (deadline != Clock::time_point::max()) ctx.set_deadline(deadline);
      v1::WatchMeasurementRequest req;
      req.set_id(id);
      auto reader = impl.measurements->Watch(&ctx, req);
      v1::MeasurementProgress p;
      std::optional<v1::Measurement> final_record;
      bool stopped = false;
      while (reader->Read(&p)) {
        if (cb && !cb(p)) {
          stopped = true;
          ctx.TryCancel();
          break;
        }
        if (p.ended()) final_record = p.measurement();
      }
      const grpc::Status st = reader->Finish();
      if (final_record) return *final_record;
      if (stopped) return client_error(grpc::StatusCode::CANCELLED, "stopped watching measurement " + std::to_string(id));
      RpcError e = st.ok() ? client_error(grpc::StatusCode::UNAVAILABLE, "the watch of measurement " + std::to_string(id) + " ended early")
                           : impl.error(st);
      if ((st.ok() || e.connection_lost()) && attempt < impl.options.fetch_retries) {
        std::this_thread::sleep_for(std::chrono::milliseconds(200 << std::min(attempt, 4)));
        continue;
      }
      return e;
    }
  });
}

}  // namespace

Result<v1::Measurement> Client::watch(std::int64_t id, const std::function<bool(const v1::MeasurementProgress&)>& on_progress) {
  return follow(*impl_, id, on_progress, Clock::time_point::max());
}

Result<v1::Measurement> Client::wait(std::int64_t id, std::chrono::milliseconds timeout) {
  return follow(*impl_, id, nullptr, Clock::now() + timeout);
}

Result<v1::AbortResponse> Client::abort(std::int64_t id) {
  v1::AbortRequest req;
  req.set_id(id);
  return impl_->unary<v1::AbortResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->measurements->Abort(c, q, a); });
}

Result<v1::ToolState> Client::reset_error() {
  auto r = impl_->unary<v1::ResetErrorResponse>(v1::ResetErrorRequest(),
                                                [&](auto* c, const auto& q, auto* a) { return impl_->measurements->ResetError(c, q, a); });
  if (!r.ok()) return r.error();
  return r->state();
}

Result<v1::Measurement> Client::get(std::int64_t id) {
  v1::GetMeasurementRequest req;
  req.set_id(id);
  auto r = impl_->unary<v1::GetMeasurementResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->measurements->Get(c, q, a); });
  if (!r.ok()) return r.error();
  return r->measurement();
}

Result<std::vector<v1::Measurement>> Client::list(const v1::MeasurementFilter& filter, std::size_t max_records) {
  return guarded([&]() -> Result<std::vector<v1::Measurement>> {
    std::vector<v1::Measurement> out;
    v1::ListMeasurementsRequest req;
    *req.mutable_filter() = filter;
    std::uint32_t page = impl_->info.limits().max_page_size();
    if (page == 0) page = protocol::kDefaultPageSize;
    if (max_records > 0 && max_records < page) page = static_cast<std::uint32_t>(max_records);
    req.mutable_page()->set_page_size(page);
    for (;;) {
      auto r = impl_->unary<v1::ListMeasurementsResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->measurements->List(c, q, a); });
      if (!r.ok()) return r.error();
      for (const auto& m : r->measurements()) {
        out.push_back(m);
        if (max_records > 0 && out.size() >= max_records) return out;
      }
      if (r->next_page_token().empty()) return out;
      req.mutable_page()->set_page_token(r->next_page_token());
    }
  });
}

Result<v1::GetSummaryResponse> Client::summary(std::int64_t id) {
  v1::GetSummaryRequest req;
  req.set_id(id);
  return impl_->unary<v1::GetSummaryResponse>(req, [&](auto* c, const auto& q, auto* a) { return impl_->measurements->GetSummary(c, q, a); });
}

namespace {

enum class ChunkVerdict { kTaken, kBad, kRestart };

// One chunk of a transfer (SPEC.md "Chunked transfers"), checked: kBad for
// one out of place or failing its CRC32C (fetch again from the checked
// offset), kRestart when the object is another than the one begun (purged
// and remade) or the whole fails its CRC32C (start over). `why` says which.
ChunkVerdict take_chunk(Transfer& t, const v1::Chunk& c, std::string& why) {
  if (t.started && (c.total_size() != t.total_size || c.object_crc32c() != t.object_crc32c)) {
    why = "the object changed between streams";
    return ChunkVerdict::kRestart;
  }
  if (c.offset() != t.data.size() || c.offset() + c.data().size() > c.total_size()) {
    why = "chunk at offset " + std::to_string(c.offset()) + " where " + std::to_string(t.data.size()) + " was due";
    return ChunkVerdict::kBad;
  }
  if (protocol::crc32c(c.data()) != c.crc32c()) {
    why = "chunk at offset " + std::to_string(c.offset()) + " failed its CRC32C";
    return ChunkVerdict::kBad;
  }
  t.started = true;
  t.total_size = c.total_size();
  t.object_crc32c = c.object_crc32c();
  t.data += c.data();
  if (t.data.size() == t.total_size) {
    if (protocol::crc32c(t.data) != t.object_crc32c) {
      why = "the whole object failed its CRC32C";
      return ChunkVerdict::kRestart;
    }
    t.complete = true;
  }
  return ChunkVerdict::kTaken;
}

// How a fetch's stream ended that did not bring the whole object: the
// daemon's own answer, which a retry cannot change (returned), or a lost
// or expired stream, resumed (nothing returned; `why` says what, with
// `early` for a stream that ended OK before its end).
std::optional<RpcError> unless_resumable(Client::Impl& impl, const grpc::Status& st, const char* early, std::string& why) {
  if (st.ok()) {
    why = early;
    return std::nullopt;
  }
  RpcError e = impl.error(st);
  if (!e.connection_lost() && e.grpc_code != grpc::StatusCode::DEADLINE_EXCEEDED) return e;
  why = e.message;
  return std::nullopt;
}

}  // namespace

Result<void> Client::fetch_map_into(std::int64_t id, const std::string& name, Transfer& t, const FetchOptions& options) {
  return guarded([&]() -> Result<void> {
    int failures = 0;
    std::string why;
    while (!t.complete) {
      grpc::ClientContext ctx;
      // SPEC.md "Deadlines": proportional to the size. Before the first
      // chunk the size is unknown: a minute covers the largest map on a
      // slow link; then the unary deadline plus 2 s per MiB left.
      std::chrono::milliseconds timeout(60000);
      if (t.started)
        timeout = impl_->options.call_timeout +
                  std::chrono::milliseconds(2000 * ((t.total_size - t.data.size()) >> 20) + 2000);
      impl_->prepare(ctx, timeout);
      if (failures > 0) ctx.set_wait_for_ready(true);
      v1::FetchMapRequest req;
      req.set_id(id);
      req.set_map(name);
      req.set_encoding(options.encoding);
      req.set_offset(t.data.size());
      req.set_chunk_bytes(options.chunk_bytes != 0 ? options.chunk_bytes : impl_->options.chunk_bytes);
      auto reader = impl_->measurements->FetchMap(&ctx, req);
      v1::FetchMapResponse r;
      bool bad = false, stopped = false, restart = false, left_early = true;
      while ((left_early = reader->Read(&r))) {
        if (r.has_grid()) {
          set_grid(r.grid(), t.grid);
          t.unit = r.unit();
        }
        const ChunkVerdict v = take_chunk(t, r.chunk(), why);
        bad = v == ChunkVerdict::kBad;
        restart = v == ChunkVerdict::kRestart;
        if (bad || restart) break;
        if (options.on_chunk && !options.on_chunk(t.data.size(), t.total_size)) {
          stopped = !t.complete;
          break;
        }
        if (t.complete) break;
      }
      // Leaving a stream before its end cancels it (the server stops);
      // one that ended by itself keeps its status (NOT_FOUND naming "map").
      if (left_early) ctx.TryCancel();
      const grpc::Status st = reader->Finish();
      if (t.complete) return {};
      if (stopped)
        return client_error(grpc::StatusCode::CANCELLED, "fetch of map \"" + name + "\" stopped by the caller at byte " +
                                                              std::to_string(t.data.size()) + " of " + std::to_string(t.total_size));
      if (restart) {
        t = Transfer{};
      } else if (!bad) {
        if (auto e = unless_resumable(*impl_, st, "the stream ended before the last chunk", why)) return *e;
      }
      if (++failures > impl_->options.fetch_retries)
        return client_error(grpc::StatusCode::DATA_LOSS, "fetch of map \"" + name + "\" of measurement " + std::to_string(id) +
                                                              " failed after " + std::to_string(failures) + " attempts: " + why);
      std::this_thread::sleep_for(std::chrono::milliseconds(100 << std::min(failures, 5)));
    }
    return {};
  });
}

Result<void> Client::fetch_frames(std::int64_t id, FramesTransfer& f, const std::function<bool(const Frame&)>& on_frame,
                                  std::uint32_t chunk_bytes) {
  return guarded([&]() -> Result<void> {
    int failures = 0;
    std::string why;
    while (!f.complete) {
      grpc::ClientContext ctx;
      // One stream carries many frames: a minute each, and a stream that
      // runs out is resumed from what it brought (as a lost one is).
      impl_->prepare(ctx, std::chrono::milliseconds(60000));
      if (failures > 0) ctx.set_wait_for_ready(true);
      v1::FetchFramesRequest req;
      req.set_id(id);
      req.set_frame_index(f.next_index);
      req.set_offset(f.current.data.size());
      req.set_chunk_bytes(chunk_bytes != 0 ? chunk_bytes : impl_->options.chunk_bytes);
      auto reader = impl_->measurements->FetchFrames(&ctx, req);
      v1::FetchFramesResponse r;
      bool bad = false, stopped = false, progressed = false, left_early = true;
      while ((left_early = reader->Read(&r))) {
        if (r.frame_index() != f.next_index || f.next_index >= r.frame_count()) {
          why = "frame " + std::to_string(r.frame_index()) + " while " + std::to_string(f.next_index) + " was due";
          bad = true;
          break;
        }
        f.frame_count = r.frame_count();
        if (!r.name().empty()) f.current_name = r.name();
        const ChunkVerdict v = take_chunk(f.current, r.chunk(), why);
        if (v == ChunkVerdict::kRestart) f.current = Transfer{};
        if (v != ChunkVerdict::kTaken) {
          bad = true;
          break;
        }
        progressed = true;
        if (!f.current.complete) continue;
        Frame frame{f.next_index, f.frame_count, std::move(f.current_name), std::move(f.current.data)};
        f.current = Transfer{};
        f.current_name.clear();
        f.complete = ++f.next_index >= f.frame_count;
        if (on_frame && !on_frame(frame)) stopped = !f.complete;
        if (stopped || f.complete) break;
      }
      if (left_early) ctx.TryCancel();
      const grpc::Status st = reader->Finish();
      if (f.complete) return {};
      if (stopped)
        return client_error(grpc::StatusCode::CANCELLED, "fetch of the frames of measurement " + std::to_string(id) +
                                                              " stopped by the caller before frame " + std::to_string(f.next_index));
      if (!bad)
        if (auto e = unless_resumable(*impl_, st, "the stream ended before the last frame", why)) return *e;
      failures = progressed ? 1 : failures + 1;
      if (failures > impl_->options.fetch_retries)
        return client_error(grpc::StatusCode::DATA_LOSS, "fetch of frame " + std::to_string(f.next_index) + " of measurement " +
                                                              std::to_string(id) + " failed after " + std::to_string(failures) +
                                                              " attempts: " + why);
      std::this_thread::sleep_for(std::chrono::milliseconds(100 << std::min(failures, 5)));
    }
    return {};
  });
}

Result<std::string> Client::fetch_map_bytes(std::int64_t id, const std::string& name, v1::MapEncoding encoding) {
  Transfer t;
  FetchOptions o;
  o.encoding = encoding;
  auto r = fetch_map_into(id, name, t, o);
  if (!r.ok()) return r.error();
  return std::move(t.data);
}

Result<MapData> Client::fetch_map(std::int64_t id, const std::string& name) {
  return guarded([&]() -> Result<MapData> {
    Transfer t;
    FetchOptions o;
    o.encoding = v1::MAP_ENCODING_RAW_F32LE;
    auto r = fetch_map_into(id, name, t, o);
    if (!r.ok()) return r.error();
    MapData m;
    m.grid = t.grid;
    m.unit = t.unit;
    if (!decode_raw_f32le(t.data, m))
      return client_error(grpc::StatusCode::DATA_LOSS, "map \"" + name + "\": " + std::to_string(t.data.size()) +
                                                            " bytes do not fit its " + std::to_string(m.grid.nx) + " x " +
                                                            std::to_string(m.grid.ny) + " grid");
    return m;
  });
}

bool decode_raw_f32le(const std::string& bytes, MapData& out) {
  const std::size_t n = out.grid.size();
  if (bytes.size() != n * 4) return false;
  out.values.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    std::uint32_t u = 0;
    for (int b = 3; b >= 0; --b) u = (u << 8) | static_cast<unsigned char>(bytes[4 * k + static_cast<std::size_t>(b)]);
    out.values[k] = std::bit_cast<float>(u);
  }
  return true;
}

std::string to_string(v1::ToolState s) { return enum_name<v1::ToolState>(v1::ToolState_Name(s), "TOOL_STATE_", s); }
std::string to_string(v1::MeasurementState s) {
  return enum_name<v1::MeasurementState>(v1::MeasurementState_Name(s), "MEASUREMENT_STATE_", s);
}
std::string to_string(v1::MeasurementKind k) { return enum_name<v1::MeasurementKind>(v1::MeasurementKind_Name(k), "MEASUREMENT_KIND_", k); }
std::string to_string(v1::Judgement j) { return enum_name<v1::Judgement>(v1::Judgement_Name(j), "JUDGEMENT_", j); }
std::string to_string(v1::EventType t) { return enum_name<v1::EventType>(v1::EventType_Name(t), "EVENT_TYPE_", t); }

std::optional<v1::MeasurementKind> kind_from_string(const std::string& text) {
  if (text == "single") return v1::MEASUREMENT_KIND_SINGLE;
  if (text == "pre") return v1::MEASUREMENT_KIND_PRE;
  if (text == "post") return v1::MEASUREMENT_KIND_POST;
  return std::nullopt;
}

}  // namespace pmd
