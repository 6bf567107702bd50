// Tool (info, status, events), Calibration (the list) and Config (read).
#include <unistd.h>

#include <set>

#include <grpc/grpc_security_constants.h>
#include <google/protobuf/descriptor.h>
#include <spdlog/spdlog.h>

#include "api/convert.hpp"
#include "api/services.hpp"
#include "pmd/protocol/api.hpp"
#include "pmd/v1/calibration.grpc.pb.h"
#include "pmd/v1/config.grpc.pb.h"
#include "pmd/v1/tool.grpc.pb.h"

#ifndef PMD_VERSION
#define PMD_VERSION "0.1.0"
#endif
#ifndef PMD_REVISION
#define PMD_REVISION "unknown"
#endif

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
    out->set_daemon_version(PMD_VERSION);
    out->set_build_revision(PMD_REVISION);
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
    out->set_results_since_start(t.results);
    out->set_last_result_id(static_cast<std::int64_t>(t.last_result_id));
    out->set_active_calibration_id(s_.controller.calibration_id());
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

class CalibrationService final : public v1::Calibration::Service {
 public:
  explicit CalibrationService(Shared& s) : s_(s) {}
  grpc::Status Upload(grpc::ServerContext* ctx, grpc::ServerReader<v1::UploadCalibrationRequest>*, v1::UploadCalibrationResponse*) override {
    return not_yet(s_, ctx, v1::Calibration::service_full_name(), "Upload");
  }
  grpc::Status Activate(grpc::ServerContext* ctx, const v1::ActivateCalibrationRequest*, v1::ActivateCalibrationResponse*) override {
    return not_yet(s_, ctx, v1::Calibration::service_full_name(), "Activate");
  }
  grpc::Status Verify(grpc::ServerContext* ctx, const v1::VerifyCalibrationRequest*, v1::VerifyCalibrationResponse*) override {
    return not_yet(s_, ctx, v1::Calibration::service_full_name(), "Verify");
  }
  grpc::Status List(grpc::ServerContext* ctx, const v1::ListCalibrationsRequest*, v1::ListCalibrationsResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Calibration::service_full_name(), "List", &caller); !st.ok()) return st;
    // The calibration pmdd was started with; uploads and activation are
    // not served yet (UNIMPLEMENTED), so it is the only one.
    const std::string& id = s_.controller.calibration_id();
    if (!id.empty()) {
      auto* c = out->add_calibrations();
      c->set_id(id);
      c->set_active(true);
      const auto& file = s_.controller.config().calibration;
      c->set_label(file ? file->string() : "the simulator's own geometry");
      if (file) {
        std::error_code ec;
        c->set_bytes(std::filesystem::file_size(*file, ec));
      }
    }
    return grpc::Status::OK;
  }

 private:
  Shared& s_;
};

class ConfigService final : public v1::Config::Service {
 public:
  explicit ConfigService(Shared& s) : s_(s) {}
  grpc::Status Set(grpc::ServerContext* ctx, const v1::SetConfigRequest*, v1::SetConfigResponse*) override {
    return not_yet(s_, ctx, v1::Config::service_full_name(), "Set");
  }
  grpc::Status Get(grpc::ServerContext* ctx, const v1::GetConfigRequest*, v1::GetConfigResponse* out) override {
    Caller caller;
    if (auto st = s_.check(ctx, v1::Config::service_full_name(), "Get", &caller); !st.ok()) return st;
    out->set_json(s_.config.document.dump(2));
    out->set_effective_json(s_.config.document.dump(2));
    out->set_revision(std::to_string(std::hash<std::string>{}(s_.config.document.dump())));
    return grpc::Status::OK;
  }

 private:
  Shared& s_;
};

}  // namespace

std::unique_ptr<grpc::Service> make_tool_service(Shared& s) { return std::make_unique<ToolService>(s); }
std::unique_ptr<grpc::Service> make_calibration_service(Shared& s) { return std::make_unique<CalibrationService>(s); }
std::unique_ptr<grpc::Service> make_config_service(Shared& s) { return std::make_unique<ConfigService>(s); }

std::vector<std::string> capabilities() { return {"measurements.fetch_map", "measurements.fetch_frames"}; }

}  // namespace pmd::api
