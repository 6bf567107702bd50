// Tool (info, status, events), Calibration (the list) and Config (read).
#include <unistd.h>

#include <algorithm>
#include <map>
#include <set>

#include <grpc/grpc_security_constants.h>
#include <google/protobuf/descriptor.h>
#include "controller/daemon_log.hpp"

#include "api/convert.hpp"
#include "api/services.hpp"
#include "base/version.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/files.hpp"
#include "json/json_fields.hpp"
#include "pipeline/result_io.hpp"
#include "pmd/protocol/api.hpp"
#include "pmd/protocol/crc32c.hpp"
#include "pmd/v1/calibration.grpc.pb.h"
#include "pmd/v1/config.grpc.pb.h"
#include "pmd/v1/tool.grpc.pb.h"


namespace pmd::api {
namespace {

using namespace std::chrono_literals;

// SPEC.md's capability "tls" is the connection's: the same pmdd answers
// without it on its Unix socket.
bool over_tls(const grpc::ServerContext& ctx) {
  const auto auth = ctx.auth_context();
  if (!auth) return false;
  for (const auto& v : auth->FindPropertyValues(GRPC_TRANSPORT_SECURITY_TYPE_PROPERTY_NAME))
    if (std::string(v.data(), v.size()) == GRPC_SSL_TRANSPORT_SECURITY_TYPE) return true;
  return false;
}

class ToolService final : public v1::Tool::Service {
 public:
  explicit ToolService(Shared& s) : s_(s) {}

  grpc::Status GetInfo(grpc::ServerContext* ctx, const v1::GetInfoRequest*, v1::GetInfoResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Tool::service_full_name(), "GetInfo", &caller); !st.ok()) return st;
    out->set_product("pmdd");
    out->set_daemon_version(std::string(pmd::version()));
    out->set_build_revision(std::string(pmd::build_revision()));
    out->set_api_major(protocol::kApiMajor);
    out->set_api_minor(protocol::kApiMinor);
    for (const auto& c : capabilities()) out->add_capabilities(c);
    if (over_tls(*ctx)) out->add_capabilities("tls");
    protocol::default_limits(*out->mutable_limits());
    out->set_tool_id(s_.config.tool_id);
    char host[256] = {};
    if (gethostname(host, sizeof host - 1) == 0) out->set_hostname(host);
    auto& c = s_.controller;
    out->set_simulated(c.simulated());
    const nlohmann::json& hw = c.config().hardware;
    for (const char* device : {"display", "camera", "trigger", "stage"}) {
      std::string backend = "sim";
      if (hw.is_object() && hw.contains(device) && hw[device].is_object() && hw[device].contains("backend") &&
          hw[device]["backend"].is_string())
        backend = hw[device]["backend"].get<std::string>();
      (*out->mutable_backends())[device] = backend;
    }
    out->set_active_calibration_id(c.calibration_id());
    return grpc::Status::OK;
  }

  grpc::Status GetStatus(grpc::ServerContext* ctx, const v1::GetStatusRequest*, v1::GetStatusResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Tool::service_full_name(), "GetStatus", &caller); !st.ok()) return st;
    const controller::ToolStatus t = s_.controller.status();
    out->set_state(to_proto(t.state));
    if (t.last_fault != controller::Fault::kNone) *out->mutable_last_error() = detail(t.last_fault, t.last_message);
    out->set_current_measurement_id(t.current_id);
    out->set_progress_percent(t.progress_percent);
    out->set_step(t.step);
    out->set_results_since_start(t.results);
    out->set_last_result_id(static_cast<std::int64_t>(t.last_result_id));
    out->set_active_calibration_id(s_.controller.calibration_id());
    out->set_calibration_valid(t.calibration_valid);
    out->set_calibration_problem(t.calibration_problem);
    out->set_time_unix_ms(now_unix_ms());
    return grpc::Status::OK;
  }

  grpc::Status WatchEvents(grpc::ServerContext* ctx, const v1::WatchEventsRequest* req, grpc::ServerWriter<v1::Event>* w) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Tool::service_full_name(), "WatchEvents", &caller); !st.ok()) return st;
    std::set<int> types;
    for (int t : req->types()) {
      if (!v1::EventType_IsValid(t) || t == v1::EVENT_TYPE_UNSPECIFIED)
        return api_error(grpc::StatusCode::INVALID_ARGUMENT, "types", "unknown EventType " + std::to_string(t));
      types.insert(t);
    }
    // Subscribed before the first event is made, so nothing falls between.
    auto sub = s_.controller.subscribe(protocol::kEventQueueCapacity);
    const controller::ToolStatus now = s_.controller.status();
    v1::Event first;
    first.set_type(v1::EVENT_TYPE_STATE);
    first.set_state(to_proto(now.state));
    first.set_measurement_id(now.current_id);
    first.set_time_unix_ms(now_unix_ms());
    if (!w->Write(first)) return grpc::Status::OK;
    while (!ctx->IsCancelled()) {
      if (s_.stopping) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "pmdd is stopping");
      auto e = sub->next(200ms);
      if (!e) continue;
      v1::Event out;
      to_proto(*e, &out);
      if (!types.empty() && out.type() != v1::EVENT_TYPE_LOST && types.count(out.type()) == 0) continue;
      // A client that does not read blocks only this thread in Write (gRPC
      // flow control); meanwhile its subscription drops the oldest events.
      if (!w->Write(out)) break;
    }
    return grpc::Status::OK;
  }

 private:
  Shared& s_;
};

// A stored calibration as the API shows it: what the file itself says
// (date, camera and panel sizes) read from it.
void calibration_info(const controller::StoredCalibration& c, bool active, v1::CalibrationInfo* out) {
  out->set_id(c.id);
  out->set_label(c.label);
  out->set_uploaded_unix_ms(c.uploaded_unix_ms);
  out->set_bytes(c.bytes);
  out->set_active(active);
  if (c.file.empty()) return;
  auto cal = read_calibration_file(c.file);
  if (!cal.ok()) return;
  if (auto t = parse_iso8601_utc(cal->created))
    out->set_created_unix_ms(std::chrono::duration_cast<std::chrono::milliseconds>(t->time_since_epoch()).count());
  out->set_camera(std::to_string(cal->camera.width) + " x " + std::to_string(cal->camera.height) + " px");
  out->set_panel(std::to_string(cal->screen.width_px) + " x " + std::to_string(cal->screen.height_px) + " px");
}

// A stored verification's answer, from its result's verification.json
// (Verify's response, List's last_verification).
Status verification_from_result(controller::Store& store, const controller::MeasurementRecord& rec, v1::VerifyCalibrationResponse* out) {
  PMD_TRY_ASSIGN(StoredVerification v, read_verification(store.result_dir(rec.id)));
  out->set_calibration_id(v.calibration_sha256);
  out->set_passed(v.passed);
  out->set_nominal_radius_mm(v.nominal_radius_mm);
  out->set_measured_radius_mm(v.measured_radius_mm);
  out->set_radius_error_pct(v.radius_error_pct);
  out->set_residual_pv_um(v.residual_pv_um);
  out->set_residual_rms_um(v.residual_rms_um);
  out->set_nodes(v.nodes);
  for (const std::string& name : v.exceeded) out->add_exceeded(name);
  out->set_measurement_id(rec.id);
  out->set_verification_json(std::move(v.json_text));
  out->set_time_unix_ms(rec.finished_unix_ms);
  return Status::Ok();
}

// The newest done verification of each calibration id, among the last 1000.
std::map<std::string, controller::MeasurementRecord> last_verifications(controller::Store& store) {
  std::map<std::string, controller::MeasurementRecord> out;
  controller::MeasurementQuery q;
  q.wafer_id = controller::kReferenceSphereWaferId;
  q.state = controller::RecordState::kDone;
  q.limit = 1000;
  auto found = store.query(q);
  if (!found.ok()) return out;
  for (const auto& r : *found) out.emplace(r.calibration_id, r);  // newest first: the first one stays
  return out;
}

class CalibrationService final : public v1::Calibration::Service {
 public:
  explicit CalibrationService(Shared& s) : s_(s) {}

  // All or nothing: the file is assembled in memory from chunks that each
  // start where the last ended and pass their CRC32C, checked whole (size,
  // CRC32C), validated, and only then stored.
  grpc::Status Upload(grpc::ServerContext* ctx, grpc::ServerReader<v1::UploadCalibrationRequest>* reader,
                      v1::UploadCalibrationResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Calibration::service_full_name(), "Upload", &caller); !st.ok()) return st;
    v1::UploadCalibrationRequest msg;
    if (!reader->Read(&msg) || !msg.has_header())
      return api_error(grpc::StatusCode::INVALID_ARGUMENT, "header", "the first message must be the UploadCalibrationHeader");
    const v1::UploadCalibrationHeader header = msg.header();
    if (header.total_size() == 0 || header.total_size() > protocol::kMaxCalibrationBytes)
      return api_error(grpc::StatusCode::INVALID_ARGUMENT, "header.total_size",
                       "must be 1 .. " + std::to_string(protocol::kMaxCalibrationBytes) + " bytes, got " + std::to_string(header.total_size()));
    std::string bytes;
    bytes.reserve(static_cast<std::size_t>(header.total_size()));
    while (reader->Read(&msg)) {
      if (!msg.has_chunk()) return api_error(grpc::StatusCode::INVALID_ARGUMENT, "header", "only the first message may be a header");
      const v1::Chunk& c = msg.chunk();
      if (c.offset() != bytes.size())
        return api_error(grpc::StatusCode::INVALID_ARGUMENT, "chunk.offset",
                         std::to_string(c.offset()) + " is not where the file so far ends (" + std::to_string(bytes.size()) + ")");
      if (bytes.size() + c.data().size() > header.total_size())
        return api_error(grpc::StatusCode::INVALID_ARGUMENT, "chunk.data", "goes beyond header.total_size");
      if (protocol::crc32c(c.data()) != c.crc32c())
        return api_error(grpc::StatusCode::DATA_LOSS, "chunk.crc32c", "chunk at " + std::to_string(c.offset()) + " is damaged: send the file again");
      bytes += c.data();
    }
    if (ctx->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "upload cancelled: nothing stored");
    if (bytes.size() != header.total_size())
      return api_error(grpc::StatusCode::INVALID_ARGUMENT, "header.total_size",
                       "the stream ended after " + std::to_string(bytes.size()) + " of " + std::to_string(header.total_size()) + " bytes: nothing stored");
    if (protocol::crc32c(bytes) != header.crc32c())
      return api_error(grpc::StatusCode::DATA_LOSS, "header.crc32c", "the file's CRC32C does not match: nothing stored, send it again");
    const controller::CalibrationOutcome o = s_.controller.upload_calibration(bytes, header.label(), header.activate());
    if (!o.ok() && o.calibration.id.empty()) {
      s_.audit_change(caller, "Calibration.Upload", header.label(), "refused: " + o.error->message());
      return status(*o.error);
    }
    s_.audit_change(caller, "Calibration.Upload", o.calibration.id,
                    std::string(o.created ? "stored" : "already stored") + (header.activate() ? (o.ok() ? ", activated" : ", not activated: " + o.error->message()) : ""));
    if (!o.ok()) return status(*o.error);  // stored, but the activation was refused
    controller::log_of(controller::LogComponent::kApi)->info("API: calibration {} {} by {} ({})", o.calibration.id, o.created ? "uploaded" : "uploaded again", role_name(caller.role), caller.client);
    calibration_info(o.calibration, s_.controller.calibration_id() == o.calibration.id, out->mutable_calibration());
    out->set_created(o.created);
    return grpc::Status::OK;
  }

  grpc::Status Activate(grpc::ServerContext* ctx, const v1::ActivateCalibrationRequest* req, v1::ActivateCalibrationResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Calibration::service_full_name(), "Activate", &caller); !st.ok()) return st;
    if (auto known = s_.controller.calibration_store().get(req->id()); !known.ok()) return status(known.error());
    const controller::CalibrationOutcome o = s_.controller.activate_calibration(req->id());
    s_.audit_change(caller, "Calibration.Activate", req->id(), o.ok() ? "activated" : "refused: " + o.error->message());
    if (!o.ok()) return status(*o.error);
    controller::log_of(controller::LogComponent::kApi)->info("API: calibration {} activated by {} ({})", req->id(), role_name(caller.role), caller.client);
    calibration_info(o.calibration, true, out->mutable_calibration());
    return grpc::Status::OK;
  }

  // Runs a verification measurement and answers when it has ended. A
  // caller that cancels (or whose deadline passes) aborts it.
  grpc::Status Verify(grpc::ServerContext* ctx, const v1::VerifyCalibrationRequest* req, v1::VerifyCalibrationResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Calibration::service_full_name(), "Verify", &caller); !st.ok()) return st;
    controller::VerifyRequest r;
    r.calibration_id = req->calibration_id();
    r.radius_mm = req->radius_mm();
    r.aperture_mm = req->aperture_mm();
    r.nominal_z_mm = req->nominal_z_mm();
    r.grid_mm = req->grid_mm();
    r.edge_exclusion_mm = req->edge_exclusion_mm();
    if (req->has_max_radius_error_pct()) r.tolerance.max_radius_error_pct = req->max_radius_error_pct();
    if (req->has_max_pv_um()) r.tolerance.max_pv_um = req->max_pv_um();
    if (req->has_max_rms_um()) r.tolerance.max_rms_um = req->max_rms_um();
    r.recipe = req->recipe();
    const controller::StartOutcome started = s_.controller.verify(r);
    if (!started.ok()) return status(*started.error);
    const std::int64_t id = started.id;
    controller::log_of(controller::LogComponent::kApi)->info("API: verification {} of calibration {} started by {} ({})", id,
                 r.calibration_id.empty() ? s_.controller.calibration_id() : r.calibration_id, role_name(caller.role), caller.client);
    for (;;) {
      if (ctx->IsCancelled()) {
        if (s_.controller.status().current_id == id) (void)s_.controller.abort();
        return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled: verification measurement " + std::to_string(id) + " aborted");
      }
      if (s_.stopping) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "pmdd is stopping");
      if (s_.controller.wait(id, 200ms).ok()) break;
    }
    auto rec = s_.controller.store().get(id);
    if (!rec.ok()) return status(rec.error());
    if (rec->state != controller::RecordState::kDone)
      return status(controller::FaultError{static_cast<controller::Fault>(rec->error_code),
                                           Error{ErrorCode::kInternal, "measurement " + std::to_string(id), rec->error_message}});
    if (Status st = verification_from_result(s_.controller.store(), *rec, out); !st) return status(st.error());
    controller::log_of(controller::LogComponent::kApi)->info("API: verification {}: {}", id, out->passed() ? "passed" : "not passed");
    return grpc::Status::OK;
  }

  // Fits the screen from the tool's capture-only views and stores the
  // calibration, not active; answers when the fit has ended. Audited
  // whether stored or refused.
  grpc::Status Fit(grpc::ServerContext* ctx, const v1::FitCalibrationRequest* req, v1::FitCalibrationResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Calibration::service_full_name(), "Fit", &caller); !st.ok()) return st;
    if (req->view_ids_size() > static_cast<int>(controller::kMaxFitViews))
      return status(controller::fault(controller::Fault::kCalibrationViewsInvalid,
                                      invalid("view_ids", std::to_string(req->view_ids_size()) + " views; at most " +
                                                              std::to_string(controller::kMaxFitViews))));
    controller::FitRequest r;
    r.view_ids.assign(req->view_ids().begin(), req->view_ids().end());
    r.camera_json = req->camera_json();
    r.label = req->label();
    r.stride_px = req->stride_px() == 0 ? 2 : static_cast<int>(std::min<std::uint32_t>(req->stride_px(), 1000));
    r.fit_sag = !req->no_sag();
    r.kind = req->kind() == v1::FIT_KIND_CAMERA ? controller::FitKind::kCamera : controller::FitKind::kScreen;
    r.board = {static_cast<int>(std::min<std::uint32_t>(req->board_cols(), 1000)), static_cast<int>(std::min<std::uint32_t>(req->board_rows(), 1000)),
               req->board_square_mm()};
    r.check_only = req->check_only();
    std::string views;
    for (const std::int64_t id : r.view_ids) views += (views.empty() ? "" : ",") + std::to_string(id);
    controller::log_of(controller::LogComponent::kApi)->info("API: calibration fit of views {} started by {} ({})", views, role_name(caller.role), caller.client);
    auto fitted = s_.controller.fit_calibration(r);
    if (auto* e = std::get_if<controller::FaultError>(&fitted)) {
      s_.audit_change(caller, "Calibration.Fit", views, "refused: " + e->message());
      return status(*e);
    }
    const controller::FitOutcome& o = std::get<controller::FitOutcome>(fitted);
    if (r.kind == controller::FitKind::kCamera) return camera_fit_answer(caller, r, views, o, out);
    s_.audit_change(caller, "Calibration.Fit", o.stored.calibration.id,
                    std::string(o.stored.created ? "stored" : "already stored") + " from views " + views + ", not active");
    calibration_info(o.stored.calibration, s_.controller.calibration_id() == o.stored.calibration.id, out->mutable_calibration());
    out->set_created(o.stored.created);
    const ScreenCalibration& cal = o.fit.calibration;
    for (std::size_t k = 0; k < o.fit.poses.size(); ++k) {
      v1::FitView* v = out->add_views();
      v->set_measurement_id(r.view_ids[k]);
      v->set_pixels(o.fit.poses[k].pixels);
      v->set_valid(o.fit.poses[k].valid);
      v->set_correspondences(o.fit.poses[k].correspondences);
      if (k < cal.bundle.residuals.size()) {
        v->set_residual_rms_mm(cal.bundle.residuals[k].rms_mm);
        v->set_residual_rms_px(cal.bundle.residuals[k].rms_px);
      }
      if (k < cal.bundle.uncertainty.mirror_normal_deg.size()) v->set_normal_std_deg(cal.bundle.uncertainty.mirror_normal_deg[k]);
    }
    for (int i = 0; i < 3; ++i) {
      out->add_screen_translation_mm(cal.screen.t_sc[i]);
      out->add_screen_translation_std_mm(o.fit.file.screen_translation_std_mm[i]);
      out->add_screen_rotation_std_deg(o.fit.file.screen_rotation_std_deg[i]);
    }
    out->set_sag_pv_mm(o.fit.file.sag_pv_mm);
    out->set_seconds(cal.time_s);
    for (std::size_t k = 0; k < o.fit.poses.size(); ++k)
      for (const std::string& w : o.fit.poses[k].warnings) out->add_warnings("measurement " + std::to_string(r.view_ids[k]) + ": " + w);
    for (const std::string& w : o.fit.file.warnings) out->add_warnings(w);
    out->set_calibration_json(o.bytes);
    controller::log_of(controller::LogComponent::kApi)->info("API: calibration {} fitted from views {} ({:.1f} s)", o.stored.calibration.id, views, cal.time_s);
    return grpc::Status::OK;
  }

  // A camera fit's answer: each view's board and, unless only checked,
  // the intrinsics and camera.json (nothing is stored on the tool).
  grpc::Status camera_fit_answer(const Caller& caller, const controller::FitRequest& r, const std::string& views,
                                 const controller::FitOutcome& o, v1::FitCalibrationResponse* out) {
    for (std::size_t k = 0; k < o.boards.size(); ++k) {
      v1::FitView* v = out->add_views();
      v->set_measurement_id(r.view_ids[k]);
      v->set_corners(static_cast<std::uint32_t>(o.boards[k].corners));
      v->set_coverage(o.boards[k].coverage);
      if (o.camera && k < o.camera->views.size()) v->set_residual_rms_px(o.camera->views[k].rms_px);
    }
    if (o.camera) {
      const CameraCalibration& c = *o.camera;
      for (double x : {c.camera.K(0, 0), c.camera.K(1, 1), c.camera.K(0, 2), c.camera.K(1, 2)}) out->add_intrinsics(x);
      for (double x : {c.std.fx, c.std.fy, c.std.cx, c.std.cy}) out->add_intrinsics_std(x);
      out->set_camera_rms_px(c.rms_px);
      out->set_camera_json(o.camera_json);
      for (const std::string& w : c.warnings) out->add_warnings(w);
    }
    s_.audit_change(caller, "Calibration.Fit", views,
                    r.check_only ? "board views checked" : "camera fitted (camera.json returned, nothing stored)");
    return grpc::Status::OK;
  }

  grpc::Status List(grpc::ServerContext* ctx, const v1::ListCalibrationsRequest*, v1::ListCalibrationsResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Calibration::service_full_name(), "List", &caller); !st.ok()) return st;
    const std::string active = s_.controller.calibration_id();
    auto all = s_.controller.calibrations();
    if (!all.ok()) return status(all.error());
    const bool listed = std::any_of(all->begin(), all->end(), [&](const auto& c) { return c.id == active; });
    if (!listed && !active.empty()) {  // the simulator's own geometry ("sim-truth")
      auto* c = out->add_calibrations();
      c->set_id(active);
      c->set_active(true);
      c->set_label("the simulator's own geometry");
    }
    for (const auto& c : *all) calibration_info(c, c.id == active, out->add_calibrations());
    const auto last = last_verifications(s_.controller.store());
    for (auto& c : *out->mutable_calibrations())
      if (auto it = last.find(c.id()); it != last.end())
        (void)verification_from_result(s_.controller.store(), it->second, c.mutable_last_verification());
    return grpc::Status::OK;
  }

 private:
  Shared& s_;
};

// Opaque revision of a stored config: the CRC32C of its canonical text.
std::string revision(const nlohmann::json& doc) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", protocol::crc32c(doc.dump()));
  return buf;
}

// JSON paths whose values differ between two configs, to the second level
// ("api.tcp", "processing").
std::vector<std::string> changed_paths(const nlohmann::json& a, const nlohmann::json& b) {
  std::set<std::string> keys;
  for (const auto* d : {&a, &b})
    if (d->is_object())
      for (const auto& [k, v] : d->items()) keys.insert(k);
  std::vector<std::string> out;
  for (const auto& k : keys) {
    const nlohmann::json* x = a.is_object() ? jf::optional_member(a, k.c_str()) : nullptr;
    const nlohmann::json* y = b.is_object() ? jf::optional_member(b, k.c_str()) : nullptr;
    if (x && y && *x == *y) continue;
    if (x && y && x->is_object() && y->is_object()) {
      for (const auto& sub : changed_paths(*x, *y)) out.push_back(k + "." + sub.substr(0, sub.find('.')));
      out.erase(std::unique(out.begin(), out.end()), out.end());
    } else {
      out.push_back(k);
    }
  }
  return out;
}

// What Config.Set can change in a running pmdd (docs/config.md "Changing
// it through the API"): the log's levels (not its target), the store's
// quota, and the PLC server's live fields when it runs (its section an
// object before and after: "plc": false to on is a restart).
// Everything else is read at start only.
bool applies_at_once(const std::string& path, bool plc_serving) {
  if (path == "log" || path == "log.level" || path == "log.components" || path == "store" || path == "store.quota_mb") return true;
  return plc_serving && path.rfind("plc.", 0) == 0 && controller::PlcServer::changes_while_serving(path.substr(4));
}

// A key applied at once that would change what a running measurement does:
// the quota (its finish purges by it) and the PLC's (the PLC is in the
// middle of its handshake). The log's levels change nothing it does.
bool affects_a_measurement(const std::string& path) { return path.rfind("log", 0) != 0; }

// The log's target in a config document ("auto" when it says none).
std::string log_target(const nlohmann::json& doc) {
  const nlohmann::json* log = doc.is_object() ? jf::optional_member(doc, "log") : nullptr;
  const nlohmann::json* t = log != nullptr && log->is_object() ? jf::optional_member(*log, "target") : nullptr;
  return t != nullptr && t->is_string() ? t->get<std::string>() : "auto";
}

class ConfigService final : public v1::Config::Service {
 public:
  explicit ConfigService(Shared& s) : s_(s) {}

  // Checked as pmdd reads it at start, written atomically to the file pmdd
  // was started with, in effect at pmdd's next start.
  grpc::Status Set(grpc::ServerContext* ctx, const v1::SetConfigRequest* req, v1::SetConfigResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Config::service_full_name(), "Set", &caller); !st.ok()) return st;
    auto doc = jf::parse_json_text(req->json(), "config");
    if (!doc.ok()) return api_error(grpc::StatusCode::INVALID_ARGUMENT, doc.error().field, doc.error().reason);
    if (Status st = check_config_document(*doc, "config", s_.controller.config().state_dir); !st.ok()) {
      if (!req->validate_only()) s_.audit_change(caller, "Config.Set", "config", "refused: " + st.error().message());
      return api_error(grpc::StatusCode::INVALID_ARGUMENT, st.error().field, st.error().reason);
    }
    std::lock_guard lock(s_.config_mu);
    if (!req->expected_revision().empty() && req->expected_revision() != revision(s_.stored_config))
      return api_error(grpc::StatusCode::ABORTED, "expected_revision",
                       "the config changed since revision " + req->expected_revision() + " (now " + revision(s_.stored_config) +
                           "): Get it again");
    const nlohmann::json next = controller::strip_comments(*doc);
    // Against what runs now: a key set live by an earlier Set is not
    // changed again.
    const bool plc_serving = s_.config.plc != nullptr;
    // A PLC that serves with no "plc" section runs on its defaults: a
    // section added (or removed) changes the keys it names, not "plc".
    nlohmann::json live_view = s_.live_config, next_view = next;
    if (plc_serving)
      for (nlohmann::json* d : {&live_view, &next_view})
        if (d->is_object() && !d->contains("plc")) (*d)["plc"] = nlohmann::json::object();
    for (const auto& p : changed_paths(live_view, next_view)) {
      if (applies_at_once(p, plc_serving)) out->add_applied(p);
      else out->add_restart_required(p);
    }
    // A whole log section added or removed may also change its target,
    // which waits for the restart like "log.target" itself.
    if (log_target(s_.live_config) != log_target(next) &&
        std::find(out->restart_required().begin(), out->restart_required().end(), "log.target") == out->restart_required().end())
      out->add_restart_required("log.target");
    if (req->validate_only()) {
      out->set_revision(revision(s_.stored_config));
      return grpc::Status::OK;
    }
    if (s_.config.config_file.empty())
      return api_error(grpc::StatusCode::FAILED_PRECONDITION, "config",
                       "pmdd runs without a config file (--config): there is no file to write");
    // While a measurement runs, only what cannot change it: keys for the
    // next start (the file alone) and the log's levels; a key that would
    // apply at once and affect it is refused by name, and nothing written.
    const controller::State state = s_.controller.status().state;
    if (state == controller::State::kLoading || state == controller::State::kCapturing || state == controller::State::kProcessing ||
        state == controller::State::kAborting)
      for (const auto& p : out->applied())
        if (affects_a_measurement(p))
          return status(controller::fault(
              controller::Fault::kBusy,
              Error{ErrorCode::kBusy, "config." + p,
                    "applies at once and a measurement is " + std::string(controller::to_string(state)) + ": set it when the tool is ready"}));
    if (Status st = write_text_atomic(s_.config.config_file, doc->dump(2) + "\n"); !st.ok()) {
      s_.audit_change(caller, "Config.Set", s_.config.config_file.string(), "failed: " + st.error().message());
      return status(st.error());
    }
    s_.stored_config = *doc;
    out->set_revision(revision(s_.stored_config));
    apply_at_once(next, *out);
    std::string now, later;
    for (const auto& p : out->applied()) now += (now.empty() ? "" : ", ") + p;
    for (const auto& p : out->restart_required()) later += (later.empty() ? "" : ", ") + p;
    s_.audit_change(caller, "Config.Set", s_.config.config_file.string(),
                    "written, revision " + out->revision() + "; in effect now: " + (now.empty() ? "-" : now) +
                        "; at the next start: " + (later.empty() ? "-" : later));
    controller::log_of(controller::LogComponent::kApi)
        ->info("API: config {} written by {} ({}); in effect now: {}; at the next start: {}", s_.config.config_file.string(),
               role_name(caller.role), caller.client, now.empty() ? "-" : now, later.empty() ? "-" : later);
    return grpc::Status::OK;
  }

  // The keys of out.applied, from the checked document `next`: the parse
  // cannot fail (check_config_document passed); what runs now is updated.
  void apply_at_once(const nlohmann::json& next, const v1::SetConfigResponse& out) {
    bool log = false, store = false, plc = false;
    for (const auto& p : out.applied()) {
      log = log || p.rfind("log", 0) == 0;
      store = store || p.rfind("store", 0) == 0;
      plc = plc || p.rfind("plc.", 0) == 0;
    }
    if (log)
      if (auto c = controller::log_config_from_json(jf::optional_member(next, "log"), "config.log"); c.ok()) {
        controller::set_log_levels(*c);
        // The levels run now; the target is still the one pmdd started
        // with, and stays a change for the next start.
        const nlohmann::json* before = jf::optional_member(s_.live_config, "log");
        const nlohmann::json* old_target = before != nullptr ? jf::optional_member(*before, "target") : nullptr;
        const nlohmann::json kept_target = old_target != nullptr ? *old_target : nlohmann::json();
        set_member(s_.live_config, "log", next);
        if (nlohmann::json* l = s_.live_config.contains("log") ? &s_.live_config["log"] : nullptr; l != nullptr && l->is_object()) {
          if (kept_target.is_null()) l->erase("target");
          else (*l)["target"] = kept_target;
        }
      }
    if (store)
      if (auto cc = controller::controller_config_from_json(controller::controller_part(next), "config"); cc.ok()) {
        s_.controller.store().set_quota(cc->quota_bytes);
        set_member(s_.live_config, "store", next);
      }
    if (plc)
      if (auto pc = controller::plc_config_from_json(next.contains("plc") ? next["plc"] : nlohmann::json::object(), "config.plc"); pc.ok()) {
        s_.config.plc->apply_live(*pc);
        // Only the applied keys run now; the rest of the section waits.
        for (const auto& p : out.applied())
          if (p.rfind("plc.", 0) == 0) set_path(s_.live_config, "plc", p.substr(4), next);
      }
  }

  // live[section][key] = from[section][key], or erased when `from` has none.
  static void set_path(nlohmann::json& live, const char* section, const std::string& key, const nlohmann::json& from) {
    if (!live.is_object()) live = nlohmann::json::object();
    nlohmann::json& sec = live[section];
    if (!sec.is_object()) sec = nlohmann::json::object();
    const nlohmann::json* f = jf::optional_member(from, section);
    const nlohmann::json* v = f != nullptr ? jf::optional_member(*f, key) : nullptr;
    if (v != nullptr) sec[key] = *v;
    else sec.erase(key);
  }

  // live[key] = from[key], or erased when `from` has none.
  static void set_member(nlohmann::json& live, const char* key, const nlohmann::json& from) {
    if (!live.is_object()) live = nlohmann::json::object();
    if (const nlohmann::json* v = jf::optional_member(from, key)) live[key] = *v;
    else live.erase(key);
  }

  grpc::Status Get(grpc::ServerContext* ctx, const v1::GetConfigRequest*, v1::GetConfigResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Config::service_full_name(), "Get", &caller); !st.ok()) return st;
    std::lock_guard lock(s_.config_mu);
    out->set_json(s_.stored_config.dump(2));
    out->set_effective_json(s_.live_config.dump(2));
    out->set_revision(revision(s_.stored_config));
    return grpc::Status::OK;
  }

 private:
  Shared& s_;
};

}  // namespace

std::unique_ptr<grpc::Service> make_tool_service(Shared& s) { return std::make_unique<ToolService>(s); }
std::unique_ptr<grpc::Service> make_calibration_service(Shared& s) { return std::make_unique<CalibrationService>(s); }
std::unique_ptr<grpc::Service> make_config_service(Shared& s) { return std::make_unique<ConfigService>(s); }

std::vector<std::string> capabilities() {
  return {"measurements.fetch_map", "measurements.fetch_frames", "measurements.reprocess", "measurements.start_request_id",
          "measurements.request_id_kept", "measurements.study", "calibration.upload", "calibration.activate", "calibration.verify",
          "calibration.fit", "config.set_live"};
}

}  // namespace pmd::api
