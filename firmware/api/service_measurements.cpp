// Measurements: start, watch, abort, the records and their files. A
// result directory is immutable once its measurement is done, so every
// fetch of one object returns the same bytes and resumes by offset.
#include <limits>
#include <algorithm>
#include <bit>
#include <cstring>
#include <limits>

#include "controller/daemon_log.hpp"

#include "api/convert.hpp"
#include "api/services.hpp"
#include "pipeline/result_io.hpp"
#include "pipeline/study.hpp"
#include "dataset/images.hpp"
#include "dataset/result.hpp"
#include "json/json_fields.hpp"
#include "pmd/protocol/api.hpp"
#include "pmd/protocol/crc32c.hpp"
#include "pmd/v1/measurements.grpc.pb.h"

namespace pmd::api {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using controller::Fault;
using controller::fault;

// The map's values as float32 little-endian, row j = 0 first: the stored
// float32 samples as they are (the TIFF's header is checked against the
// grid before decoding).
Expected<std::string> raw_f32le(const ResultMap& m) {
  PMD_TRY_ASSIGN(const Image<float> img, read_tiff(m.path, ImageSize{m.grid.nx, m.grid.ny}, "the grid"));
  std::string out(img.data.size() * 4, '\0');
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(out.data(), img.data.data(), out.size());
  } else {
    for (std::size_t k = 0; k < img.data.size(); ++k) {
      std::uint32_t u;
      std::memcpy(&u, &img.data[k], 4);
      for (int b = 0; b < 4; ++b) out[4 * k + static_cast<std::size_t>(b)] = static_cast<char>((u >> (8 * b)) & 0xFF);
    }
  }
  return out;
}

grpc::Status chunk_size(std::uint32_t asked, std::uint32_t* out) {
  *out = asked == 0 ? protocol::kDefaultChunkBytes : asked;
  if (*out > protocol::kMaxChunkBytes)
    return api_error(grpc::StatusCode::INVALID_ARGUMENT, "chunk_bytes",
                     "must be at most " + std::to_string(protocol::kMaxChunkBytes) + ", got " + std::to_string(asked));
  return grpc::Status::OK;
}

// Sends `object` from `offset` in chunks through `write(chunk)`; false from
// write ends the call (the client went).
template <class Write>
grpc::Status send_chunks(const std::string& object, std::uint64_t offset, std::uint32_t chunk_bytes, grpc::ServerContext* ctx,
                         Write write) {
  if (offset > object.size())
    return api_error(grpc::StatusCode::OUT_OF_RANGE, "offset",
                     std::to_string(offset) + " is beyond the object's " + std::to_string(object.size()) + " bytes");
  const std::uint32_t whole = protocol::crc32c(object);
  std::uint64_t at = offset;
  do {
    if (ctx->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    const std::size_t n = static_cast<std::size_t>(std::min<std::uint64_t>(chunk_bytes, object.size() - at));
    v1::Chunk c;
    c.set_offset(at);
    c.set_total_size(object.size());
    c.set_data(object.data() + at, n);
    c.set_crc32c(protocol::crc32c(std::string_view(object.data() + at, n)));
    c.set_object_crc32c(whole);
    at += n;
    c.set_last(at == object.size());
    if (!write(std::move(c))) return grpc::Status::OK;
  } while (at < object.size());
  return grpc::Status::OK;
}

class MeasurementsService final : public v1::Measurements::Service {
 public:
  explicit MeasurementsService(Shared& s) : s_(s) {}

  grpc::Status Start(grpc::ServerContext* ctx, const v1::StartRequest* req, v1::StartResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "Start", &caller); !st.ok()) return st;
    controller::StartRequest r;
    r.wafer_id = req->wafer_id();
    r.lot = req->lot();
    if (req->slot() > protocol::kMaxSlot)
      return status(fault(Fault::kLotOrSlotInvalid, invalid("slot", "must be 0 .. 255, got " + std::to_string(req->slot()))));
    r.slot = static_cast<int>(req->slot());
    auto kind = from_proto(req->kind(), "kind");
    if (!kind.ok()) return status(fault(Fault::kKindInvalid, kind.error()));
    r.kind = *kind;
    r.recipe = req->recipe_name();
    if (req->has_recipe_version()) r.recipe_version = static_cast<int>(req->recipe_version());
    // Bounded before anything is read: at most kMaxStudyCount - 1 earlier members.
    if (req->study_of_size() >= kMaxStudyCount)
      return status(fault(Fault::kStudyInvalid, invalid("study_of", "at most " + std::to_string(kMaxStudyCount - 1) + " earlier members, got " +
                                                                         std::to_string(req->study_of_size()))));
    r.study_of.assign(req->study_of().begin(), req->study_of().end());
    std::string params = r.wafer_id + '\n' + r.lot + '\n' + std::to_string(r.slot) + '\n' + std::to_string(req->kind()) + '\n' +
                         r.recipe + '\n' + (r.recipe_version ? std::to_string(*r.recipe_version) : "latest");
    for (std::int64_t m : r.study_of) params += '\n' + std::to_string(m);
    std::int64_t id = 0;
    bool repeated = false;
    if (auto st = once("Start", req->request_id(), params, [&] { return s_.controller.start(r); }, &id, &repeated); !st.ok()) return st;
    if (repeated)
      controller::log_of(controller::LogComponent::kApi)->info("API: Start request {} again from {}: measurement {}", req->request_id(), caller.client, id);
    else
      controller::log_of(controller::LogComponent::kApi)->info("API: measurement {} of {} started by {} ({})", id, r.wafer_id, role_name(caller.role), caller.client);
    return record(id, out->mutable_measurement());
  }

  grpc::Status Watch(grpc::ServerContext* ctx, const v1::WatchMeasurementRequest* req,
                     grpc::ServerWriter<v1::MeasurementProgress>* w) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "Watch", &caller); !st.ok()) return st;
    const std::int64_t id = req->id();
    auto sub = s_.controller.subscribe(protocol::kEventQueueCapacity);  // before the first look at the record
    std::uint64_t lost_before = 0;
    for (;;) {
      auto r = s_.controller.store().get(id);
      if (!r.ok()) return not_found_or(r.error(), id);
      if (r->state != controller::RecordState::kRunning) {
        v1::MeasurementProgress end;
        end.set_id(id);
        end.set_state(to_proto(r->state));
        end.set_tool_state(to_proto(s_.controller.status().state));
        end.set_progress_percent(r->state == controller::RecordState::kDone ? 100 : 0);
        end.set_time_unix_ms(now_unix_ms());
        end.set_ended(true);
        to_proto(*r, end.mutable_measurement());
        end.set_lost(sub->lost() - lost_before);
        w->Write(end);
        return grpc::Status::OK;
      }
      // Until the record is final: the progress of this measurement; the
      // record is looked at again on its result event and every second.
      const auto until = std::chrono::steady_clock::now() + 1s;
      bool ended = false;
      while (!ended && std::chrono::steady_clock::now() < until) {
        if (ctx->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
        if (s_.stopping) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "pmdd is stopping");
        auto e = sub->next(200ms);
        if (!e || e->measurement_id != id) continue;
        if (e->type == controller::Event::Type::kResult) {
          ended = true;
          break;
        }
        if (e->type != controller::Event::Type::kProgress && e->type != controller::Event::Type::kWarning &&
            e->type != controller::Event::Type::kState)
          continue;
        v1::MeasurementProgress p;
        p.set_id(id);
        p.set_state(v1::MEASUREMENT_STATE_RUNNING);
        p.set_tool_state(to_proto(e->state));
        p.set_progress_percent(e->progress_percent);
        p.set_step(e->step);
        p.set_text(e->text);
        p.set_time_unix_ms(now_unix_ms());
        p.set_lost(sub->lost() - lost_before);
        lost_before = sub->lost();
        if (!w->Write(p)) return grpc::Status::OK;
      }
      if (ended) {
        // The record is final before the result event; wait() covers the
        // moment the controller settles.
        (void)s_.controller.wait(id, 5000ms);
      }
    }
  }

  grpc::Status Abort(grpc::ServerContext* ctx, const v1::AbortRequest* req, v1::AbortResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "Abort", &caller); !st.ok()) return st;
    std::int64_t id = req->id();
    if (id != 0) {
      auto r = s_.controller.store().get(id);
      if (!r.ok()) return not_found_or(r.error(), id);
      if (r->state != controller::RecordState::kRunning) {
        out->set_was_running(false);
        out->set_id(id);
        return grpc::Status::OK;
      }
    }
    const controller::ToolStatus t = s_.controller.status();
    const bool running = t.state == controller::State::kLoading || t.state == controller::State::kCapturing ||
                         t.state == controller::State::kProcessing;
    if (id == 0) id = running ? t.current_id : 0;
    if (Status st = s_.controller.abort(); !st.ok()) return status(st.error());
    controller::log_of(controller::LogComponent::kApi)->info("API: abort by {} ({}): measurement {}", role_name(caller.role), caller.client, id);
    out->set_was_running(running);
    out->set_id(id);
    return grpc::Status::OK;
  }

  grpc::Status ResetError(grpc::ServerContext* ctx, const v1::ResetErrorRequest*, v1::ResetErrorResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "ResetError", &caller); !st.ok()) return st;
    if (Status st = s_.controller.reset_error(); !st.ok()) return status(st.error());
    out->set_state(to_proto(s_.controller.status().state));
    return grpc::Status::OK;
  }

  grpc::Status Get(grpc::ServerContext* ctx, const v1::GetMeasurementRequest* req, v1::GetMeasurementResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "Get", &caller); !st.ok()) return st;
    return record(req->id(), out->mutable_measurement());
  }

  grpc::Status List(grpc::ServerContext* ctx, const v1::ListMeasurementsRequest* req, v1::ListMeasurementsResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "List", &caller); !st.ok()) return st;
    const v1::MeasurementFilter& f = req->filter();
    controller::MeasurementQuery q;
    if (f.has_wafer_id()) q.wafer_id = f.wafer_id();
    if (f.has_lot()) q.lot = f.lot();
    if (f.has_recipe_name()) q.recipe_name = f.recipe_name();
    auto state = from_proto(f.state(), "filter.state");
    if (!state.ok()) return status(state.error());
    q.state = *state;
    auto kind = from_proto(f.kind(), "filter.kind");
    if (!kind.ok()) return status(kind.error());
    q.kind = *kind;
    if (f.has_started_from_unix_ms()) q.from_unix_ms = f.started_from_unix_ms();
    if (f.has_started_to_unix_ms()) q.to_unix_ms = f.started_to_unix_ms();
    const std::uint32_t size = req->page().page_size() == 0 ? protocol::kDefaultPageSize : req->page().page_size();
    if (size > protocol::kMaxPageSize)
      return api_error(grpc::StatusCode::INVALID_ARGUMENT, "page.page_size", "must be at most " + std::to_string(protocol::kMaxPageSize));
    // A token is "<before id>.<CRC32C of the filter>": opaque to the
    // client, and bound to the filter it was made for.
    const std::string filter_key = std::to_string(protocol::crc32c(f.SerializeAsString()));
    if (!req->page().page_token().empty()) {
      const std::string& t = req->page().page_token();
      const auto dot = t.find('.');
      std::int64_t before = 0;
      try {
        before = std::stoll(t.substr(0, dot));
      } catch (...) {
        before = 0;
      }
      if (dot == std::string::npos || before <= 0 || t.substr(dot + 1) != filter_key)
        return api_error(grpc::StatusCode::INVALID_ARGUMENT, "page.page_token", "not a token of this listing and filter");
      q.before_id = before;
    }
    q.limit = static_cast<int>(size) + 1;  // one more says whether a next page exists
    auto rows = s_.controller.store().query(q);
    if (!rows.ok()) return status(rows.error());
    const bool more = rows->size() > size;
    if (more) rows->resize(size);
    for (const auto& r : *rows) to_proto(r, out->add_measurements());
    if (more) out->set_next_page_token(std::to_string(rows->back().id) + "." + filter_key);
    return grpc::Status::OK;
  }

  grpc::Status GetSummary(grpc::ServerContext* ctx, const v1::GetSummaryRequest* req, v1::GetSummaryResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "GetSummary", &caller); !st.ok()) return st;
    if (auto st = record(req->id(), out->mutable_measurement()); !st.ok()) return st;
    if (out->measurement().state() != v1::MEASUREMENT_STATE_DONE) return grpc::Status::OK;
    const fs::path dir = s_.controller.store().result_dir(req->id());
    auto text = read_summary_text(dir);
    if (!text.ok()) return status(text.error());
    out->set_summary_json(*text);
    auto maps = list_result_maps(dir);
    if (!maps.ok()) return status(maps.error());
    // Sizes and CRCs as recorded when the result was made; a result made
    // before files.json was recorded has its files read instead.
    auto recorded = read_result_file_list(dir);
    if (!recorded.ok()) return status(recorded.error());
    const auto file_of = [&](const fs::path& path) -> Expected<ResultFile> {
      if (auto it = recorded->find(path.lexically_relative(dir).generic_string()); it != recorded->end()) return it->second;
      PMD_TRY_ASSIGN(const std::string bytes, read_text(path));
      return ResultFile{bytes.size(), protocol::crc32c(bytes)};
    };
    for (const ResultMap& m : *maps) {
      auto* i = out->add_maps();
      i->set_name(m.name);
      i->set_unit(m.unit);
      set_grid(m.grid, i->mutable_grid());
      auto f = file_of(m.path);
      if (!f.ok()) return status(f.error());
      i->set_tiff_bytes(f->bytes);
      i->set_tiff_crc32c(f->crc32c);
    }
    for (const fs::path& f : list_result_frames(dir)) {
      auto* i = out->add_frames();
      i->set_name("frames/" + f.filename().string());
      const auto it = recorded->find(i->name());
      std::error_code ec;
      i->set_bytes(it != recorded->end() ? it->second.bytes : fs::file_size(f, ec));
    }
    return grpc::Status::OK;
  }

  grpc::Status FetchMap(grpc::ServerContext* ctx, const v1::FetchMapRequest* req, grpc::ServerWriter<v1::FetchMapResponse>* w) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "FetchMap", &caller); !st.ok()) return st;
    std::uint32_t chunk = 0;
    if (auto st = chunk_size(req->chunk_bytes(), &chunk); !st.ok()) return st;
    if (!v1::MapEncoding_IsValid(req->encoding()))
      return api_error(grpc::StatusCode::INVALID_ARGUMENT, "encoding", "unknown MapEncoding " + std::to_string(req->encoding()));
    if (auto st = done_result(req->id()); !st.ok()) return st;
    auto maps = list_result_maps(s_.controller.store().result_dir(req->id()));
    if (!maps.ok()) return status(maps.error());
    const auto m = std::find_if(maps->begin(), maps->end(), [&](const ResultMap& x) { return x.name == req->map(); });
    if (m == maps->end())
      return api_error(grpc::StatusCode::NOT_FOUND, "map", "measurement " + std::to_string(req->id()) + " has no map \"" + req->map() + "\"");
    auto bytes = req->encoding() == v1::MAP_ENCODING_RAW_F32LE ? raw_f32le(*m) : read_text(m->path);
    if (!bytes.ok()) return status(bytes.error());
    bool first = true;
    return send_chunks(*bytes, req->offset(), chunk, ctx, [&](v1::Chunk&& c) {
      v1::FetchMapResponse r;
      *r.mutable_chunk() = std::move(c);
      if (first) {
        set_grid(m->grid, r.mutable_grid());
        r.set_unit(m->unit);
        first = false;
      }
      return w->Write(r);
    });
  }

  grpc::Status Reprocess(grpc::ServerContext* ctx, const v1::ReprocessRequest* req, v1::ReprocessResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "Reprocess", &caller); !st.ok()) return st;
    controller::ReprocessRequest r;
    r.id = req->id();
    r.recipe = req->recipe_name();
    if (req->has_recipe_version()) {
      if (req->recipe_version() < 1 || req->recipe_version() > static_cast<std::uint32_t>(std::numeric_limits<int>::max()))
        return status(fault(Fault::kRecipeNotFound, invalid("recipe_version", "must be >= 1, got " + std::to_string(req->recipe_version()))));
      r.recipe_version = static_cast<int>(req->recipe_version());
    }
    const std::string params = std::to_string(r.id) + '\n' + r.recipe + '\n' + (r.recipe_version ? std::to_string(*r.recipe_version) : "latest");
    std::int64_t id = 0;
    bool repeated = false;
    if (auto st = once("Reprocess", req->request_id(), params, [&] { return s_.controller.reprocess(r); }, &id, &repeated); !st.ok())
      return st;
    if (!repeated)
      controller::log_of(controller::LogComponent::kApi)->info("API: measurement {} reprocesses {} with {} ({} by {})", id, r.id, r.recipe.empty() ? "its recipe" : r.recipe,
                   role_name(caller.role), caller.client);
    return record(id, out->mutable_measurement());
  }

  grpc::Status FetchFrames(grpc::ServerContext* ctx, const v1::FetchFramesRequest* req,
                           grpc::ServerWriter<v1::FetchFramesResponse>* w) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Measurements::service_full_name(), "FetchFrames", &caller); !st.ok()) return st;
    std::uint32_t chunk = 0;
    if (auto st = chunk_size(req->chunk_bytes(), &chunk); !st.ok()) return st;
    if (auto st = done_result(req->id()); !st.ok()) return st;
    const auto frames = list_result_frames(s_.controller.store().result_dir(req->id()));
    if (frames.empty())
      return status(fault(Fault::kNoRawFrames,
                          invalid("id", "measurement " + std::to_string(req->id()) + " kept no raw frames (the recipe's keep_raw_frames)")));
    if (req->frame_index() >= frames.size())
      return api_error(grpc::StatusCode::OUT_OF_RANGE, "frame_index",
                       std::to_string(req->frame_index()) + " is beyond the " + std::to_string(frames.size()) + " frames");
    for (std::size_t k = req->frame_index(); k < frames.size(); ++k) {
      auto bytes = read_text(frames[k]);
      if (!bytes.ok()) return status(bytes.error());
      bool first = true;
      bool gone = false;
      auto st = send_chunks(*bytes, k == req->frame_index() ? req->offset() : 0, chunk, ctx, [&](v1::Chunk&& c) {
        v1::FetchFramesResponse r;
        r.set_frame_index(static_cast<std::uint32_t>(k));
        r.set_frame_count(static_cast<std::uint32_t>(frames.size()));
        if (first) r.set_name("frames/" + frames[k].filename().string());
        first = false;
        *r.mutable_chunk() = std::move(c);
        gone = !w->Write(r);
        return !gone;
      });
      if (!st.ok() || gone) return st;
    }
    return grpc::Status::OK;
  }

 private:
  // A Start or Reprocess done once per request id (api/request_ids.hpp):
  // `begin` is the controller's call; its refusal is the status. Sets the
  // measurement and whether an earlier request with the id made it.
  template <class Begin>
  grpc::Status once(const char* method, const std::string& request_id, const std::string& params, Begin begin, std::int64_t* id,
                    bool* repeated) {
    grpc::Status refused;
    auto o = s_.request_ids.once(method, request_id, params, [&]() -> std::optional<std::int64_t> {
      const controller::StartOutcome started = begin();
      if (!started.ok()) {
        refused = status(*started.error);
        return std::nullopt;
      }
      return started.id;
    });
    if (!o.ok()) return status(o.error());
    if (o->failed) return refused;
    *id = o->id;
    *repeated = o->repeated;
    return grpc::Status::OK;
  }

  static void set_grid(const Grid& g, v1::Grid* out) {
    out->set_x0_mm(g.x0_mm);
    out->set_y0_mm(g.y0_mm);
    out->set_dx_mm(g.dx_mm);
    out->set_dy_mm(g.dy_mm);
    out->set_nx(static_cast<std::uint32_t>(g.nx));
    out->set_ny(static_cast<std::uint32_t>(g.ny));
  }

  grpc::Status not_found_or(const Error& e, std::int64_t id) {
    if (e.code == ErrorCode::kNotFound)
      return status(fault(Fault::kMeasurementNotFound, invalid("id", "no measurement " + std::to_string(id))));
    return status(e);
  }

  grpc::Status record(std::int64_t id, v1::Measurement* out) {
    auto r = s_.controller.store().get(id);
    if (!r.ok()) return not_found_or(r.error(), id);
    to_proto(*r, out);
    return grpc::Status::OK;
  }

  // OK when measurement `id` is done; else the refusal naming "id".
  grpc::Status done_result(std::int64_t id) {
    auto r = s_.controller.store().get(id);
    if (!r.ok()) return not_found_or(r.error(), id);
    if (r->state == controller::RecordState::kDone) return grpc::Status::OK;
    const std::string why = r->state == controller::RecordState::kRunning  ? "is still running"
                            : r->state == controller::RecordState::kPurged ? "was purged for the store's quota: its files are gone"
                                                   : std::string("is ") + controller::to_string(r->state) + ": it has no result";
    return api_error(grpc::StatusCode::FAILED_PRECONDITION, "id", "measurement " + std::to_string(id) + " " + why);
  }

  Shared& s_;
};

}  // namespace

std::unique_ptr<grpc::Service> make_measurements_service(Shared& s) { return std::make_unique<MeasurementsService>(s); }

}  // namespace pmd::api
