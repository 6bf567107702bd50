#include "api/convert.hpp"

#include <chrono>

#include "pmd/protocol/errors.hpp"

namespace pmd::api {

using controller::State;

v1::ToolState to_proto(State s) {
  switch (s) {
    case State::kIdle: return v1::TOOL_STATE_IDLE;
    case State::kReady: return v1::TOOL_STATE_READY;
    case State::kLoading: return v1::TOOL_STATE_LOADING;
    case State::kCapturing: return v1::TOOL_STATE_CAPTURING;
    case State::kProcessing: return v1::TOOL_STATE_PROCESSING;
    case State::kDone: return v1::TOOL_STATE_DONE;
    case State::kError: return v1::TOOL_STATE_ERROR;
    case State::kAborting: return v1::TOOL_STATE_ABORTING;
  }
  return v1::TOOL_STATE_UNSPECIFIED;
}

v1::MeasurementKind to_proto(controller::MeasurementKind k) {
  switch (k) {
    case controller::MeasurementKind::kSingle: return v1::MEASUREMENT_KIND_SINGLE;
    case controller::MeasurementKind::kPre: return v1::MEASUREMENT_KIND_PRE;
    case controller::MeasurementKind::kPost: return v1::MEASUREMENT_KIND_POST;
  }
  return v1::MEASUREMENT_KIND_UNSPECIFIED;
}

v1::MeasurementState to_proto(controller::RecordState s) {
  using S = controller::RecordState;
  switch (s) {
    case S::kRunning: return v1::MEASUREMENT_STATE_RUNNING;
    case S::kDone: return v1::MEASUREMENT_STATE_DONE;
    case S::kFailed: return v1::MEASUREMENT_STATE_FAILED;
    case S::kAborted: return v1::MEASUREMENT_STATE_ABORTED;
    case S::kPurged: return v1::MEASUREMENT_STATE_PURGED;
  }
  return v1::MEASUREMENT_STATE_UNSPECIFIED;
}

Expected<std::optional<controller::RecordState>> from_proto(v1::MeasurementState s, const std::string& field) {
  using S = controller::RecordState;
  switch (s) {
    case v1::MEASUREMENT_STATE_UNSPECIFIED: return std::optional<S>();
    case v1::MEASUREMENT_STATE_RUNNING: return std::optional<S>(S::kRunning);
    case v1::MEASUREMENT_STATE_DONE: return std::optional<S>(S::kDone);
    case v1::MEASUREMENT_STATE_FAILED: return std::optional<S>(S::kFailed);
    case v1::MEASUREMENT_STATE_ABORTED: return std::optional<S>(S::kAborted);
    case v1::MEASUREMENT_STATE_PURGED: return std::optional<S>(S::kPurged);
    default: return invalid(field, "unknown MeasurementState " + std::to_string(static_cast<int>(s)));
  }
}

Expected<std::optional<controller::MeasurementKind>> from_proto(v1::MeasurementKind k, const std::string& field) {
  using K = controller::MeasurementKind;
  switch (k) {
    case v1::MEASUREMENT_KIND_UNSPECIFIED: return std::optional<K>();
    case v1::MEASUREMENT_KIND_SINGLE: return std::optional<K>(K::kSingle);
    case v1::MEASUREMENT_KIND_PRE: return std::optional<K>(K::kPre);
    case v1::MEASUREMENT_KIND_POST: return std::optional<K>(K::kPost);
    default: return invalid(field, "unknown MeasurementKind " + std::to_string(static_cast<int>(k)));
  }
}

namespace {

const controller::FaultInfo* fault_info(int code) {
  for (const auto& f : controller::fault_table())
    if (controller::code(f.fault) == code) return &f;
  return nullptr;
}

v1::Judgement judgement(controller::Judgement j, controller::RecordState state) {
  if (state != controller::RecordState::kDone && state != controller::RecordState::kPurged) return v1::JUDGEMENT_UNSPECIFIED;
  if (j == controller::Judgement::kPass) return v1::JUDGEMENT_PASS;
  if (j == controller::Judgement::kFail) return v1::JUDGEMENT_FAIL;
  return v1::JUDGEMENT_NONE;
}

}  // namespace

void to_proto(const controller::MeasurementRecord& r, v1::Measurement* m) {
  m->set_id(r.id);
  m->set_wafer_id(r.wafer_id);
  m->set_lot(r.lot);
  m->set_slot(static_cast<std::uint32_t>(r.slot));
  m->set_kind(to_proto(r.kind));
  m->set_recipe_name(r.recipe_name);
  m->set_recipe_version(static_cast<std::uint32_t>(r.recipe_version));
  m->set_calibration_id(r.calibration_id);
  m->set_state(to_proto(r.state));
  m->set_error_code(static_cast<std::uint32_t>(r.error_code));
  if (const auto* f = fault_info(r.error_code); f != nullptr && r.error_code != 0) m->set_error_name(f->name);
  m->set_error_message(r.error_message);
  m->set_started_unix_ms(r.started_unix_ms);
  m->set_finished_unix_ms(r.finished_unix_ms);
  if (r.stress_mean_mpa) m->set_stress_mean_mpa(*r.stress_mean_mpa);
  if (r.stress_x_center_mpa) m->set_stress_x_center_mpa(*r.stress_x_center_mpa);
  if (r.stress_y_center_mpa) m->set_stress_y_center_mpa(*r.stress_y_center_mpa);
  if (r.bow_um) m->set_bow_um(*r.bow_um);
  if (r.warp_um) m->set_warp_um(*r.warp_um);
  if (r.radius_m) m->set_radius_m(*r.radius_m);
  m->set_judgement(judgement(r.judgement, r.state));
  if (r.pre_id) m->set_pre_id(*r.pre_id);
  if (r.reprocessed_from) m->set_reprocessed_from_id(*r.reprocessed_from);
  m->set_bytes(r.bytes);
}

void to_proto(const controller::Event& e, v1::Event* out) {
  using T = controller::Event::Type;
  switch (e.type) {
    case T::kState: out->set_type(v1::EVENT_TYPE_STATE); break;
    case T::kProgress: out->set_type(v1::EVENT_TYPE_PROGRESS); break;
    case T::kWarning: out->set_type(v1::EVENT_TYPE_WARNING); break;
    case T::kResult: out->set_type(v1::EVENT_TYPE_RESULT); break;
    case T::kLost: out->set_type(v1::EVENT_TYPE_LOST); break;
  }
  out->set_sequence(e.sequence);
  out->set_time_unix_ms(std::chrono::duration_cast<std::chrono::milliseconds>(e.time.time_since_epoch()).count());
  out->set_state(to_proto(e.state));
  out->set_measurement_id(e.measurement_id);
  out->set_progress_percent(e.progress_percent);
  out->set_step(e.step);
  out->set_text(e.text);
  if (e.fault != controller::Fault::kNone) *out->mutable_fault() = detail(e.fault, e.text);
  out->set_lost(e.lost);
}

v1::ErrorDetail detail(controller::Fault fault, const std::string& reason, const std::string& field) {
  v1::ErrorDetail d;
  const auto& i = controller::info(fault);
  d.set_code(controller::code(fault));
  d.set_name(i.name);
  d.set_field(field);
  d.set_reason(reason);
  d.set_action(i.action);
  return d;
}

v1::ErrorDetail detail(const controller::FaultError& f) { return detail(f.fault, f.error.reason, f.error.field); }

grpc::Status status(const controller::FaultError& f) { return protocol::fault_status(detail(f)); }

grpc::Status api_error(grpc::StatusCode code, const std::string& field, const std::string& reason) {
  v1::ErrorDetail d;
  d.set_field(field);
  d.set_reason(reason);
  return protocol::make_status(code, d);
}

grpc::Status status(const Error& e) {
  grpc::StatusCode c = grpc::StatusCode::INTERNAL;
  switch (e.code) {
    case ErrorCode::kInvalidArgument: c = grpc::StatusCode::INVALID_ARGUMENT; break;
    case ErrorCode::kNotFound: c = grpc::StatusCode::NOT_FOUND; break;
    case ErrorCode::kNoSpace: c = grpc::StatusCode::RESOURCE_EXHAUSTED; break;
    case ErrorCode::kTimeout: c = grpc::StatusCode::DEADLINE_EXCEEDED; break;
    case ErrorCode::kBusy: c = grpc::StatusCode::FAILED_PRECONDITION; break;
    case ErrorCode::kCancelled: c = grpc::StatusCode::CANCELLED; break;
    case ErrorCode::kDeviceLost: c = grpc::StatusCode::UNAVAILABLE; break;
    case ErrorCode::kFormat: c = grpc::StatusCode::DATA_LOSS; break;
    default: break;
  }
  return api_error(c, e.field, e.reason);
}

std::int64_t now_unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

}  // namespace pmd::api
