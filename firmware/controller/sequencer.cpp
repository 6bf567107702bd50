#include "controller/sequencer.hpp"

#include <algorithm>
#include <optional>
#include <string_view>
#include <thread>

namespace pmd::controller {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

Fault fault_of_frame_error(const Error& e) {
  if (is_out_of_memory(e)) return Fault::kOutOfMemory;
  switch (e.code) {
    case ErrorCode::kTimeout: return Fault::kFrameTimeout;
    case ErrorCode::kDeviceLost: return Fault::kCameraLost;
    case ErrorCode::kIo:
    case ErrorCode::kFormat: return Fault::kFrameIncomplete;
    default: return Fault::kFrameMismatch;
  }
}

// A camera that would not start: its own loss, memory that ran out (a
// thread or buffer it could not make: pmdd's 604, as in every step), or
// the hardware otherwise unavailable.
Fault fault_of_start_error(const Error& e) {
  return or_out_of_memory(e.code == ErrorCode::kDeviceLost ? Fault::kCameraLost : Fault::kHardwareUnavailable, e);
}

std::chrono::nanoseconds monotonic_now() { return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()); }

// Frames nobody asked for (a free-running camera, a second trigger source)
// are taken off the queue before each trigger, so the next frame is ours.
void drain(hal::Camera& camera) {
  for (int i = 0; i < 64; ++i) {
    auto f = camera.next_frame(0ms);
    if (!f.ok()) return;
  }
}

bool has(const std::vector<std::string>& names, std::string_view name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

// The vacuum on, and "vacuum_ok" active when the stage reports it.
std::optional<FaultError> hold_wafer(hal::StageIo& stage, std::chrono::milliseconds timeout) {
  if (!has(stage.output_names(), "vacuum")) return std::nullopt;
  if (Status s = stage.set_output("vacuum", true); !s.ok()) return fault(Fault::kStageIoFailed, s.error());
  if (has(stage.input_names(), "vacuum_ok"))
    if (Status s = stage.wait_input("vacuum_ok", true, timeout); !s.ok())
      return fault(s.error().code == ErrorCode::kTimeout ? Fault::kVacuumNotOk : Fault::kStageIoFailed, s.error());
  return std::nullopt;
}

// What a run keeps from frame to frame: the last accepted frame's id (a
// frame must come after it) and the capture so far.
struct RunState {
  Capture out;
  std::uint64_t last_id = 0;
  bool have_last = false;
};

// Pattern k's frame: fire, take, check that it is ours; a late, foreign or
// incomplete frame retried up to plan.retries times (after a timeout the
// acquisition restarted first). Nothing, or the fault that ends the run.
std::optional<FaultError> take_frame(hal::Devices& d, const CapturePlan& plan, std::size_t k, const std::atomic<bool>& cancel,
                                     RunState& run) {
  Capture& out = run.out;
  Error last_error{ErrorCode::kTimeout, "camera", "no frame"};
  Fault last_fault = Fault::kFrameTimeout;
  for (int attempt = 0; attempt <= plan.retries; ++attempt) {
    if (cancel) return fault(Fault::kAbortedByOperator, Error{ErrorCode::kInvalidArgument, "capture", "aborted at pattern " + std::to_string(k + 1)});
    if (attempt > 0) ++out.retries_used;
    drain(*d.camera);
    const std::uint64_t count_before = d.trigger->count();
    const auto fired_at = monotonic_now();
    if (Status s = d.trigger->fire(); !s.ok()) return fault(Fault::kTriggerFailed, s.error());
    auto f = d.camera->next_frame(plan.frame_timeout);
    if (!f.ok()) {
      last_error = f.error();
      last_fault = fault_of_frame_error(f.error());
      if (last_fault == Fault::kCameraLost || last_fault == Fault::kOutOfMemory) return fault(last_fault, last_error);
      if (last_fault == Fault::kFrameTimeout) {
        // The late frame may still come, after the next pulse: it would be
        // taken for that pulse's, and every later frame for its
        // predecessor's pattern. Restarting the acquisition drops what is
        // in flight, so the pulses and frames are in step again
        // (docs/decisions.md "Late frames").
        ++out.resyncs;
        (void)d.camera->stop();
        if (Status s = d.camera->start(); !s.ok()) return fault(fault_of_start_error(s.error()), s.error());
        run.have_last = false;  // a restarted camera may number its frames afresh
      }
      continue;
    }
    // Ours: fired exactly once for it, it arrived after the pulse, and it
    // comes after the previous frame of this run.
    const auto& fi = f->info();
    if (d.trigger->count() != count_before + 1 || fi.host_timestamp < fired_at || (run.have_last && fi.frame_id <= run.last_id)) {
      last_error = Error{ErrorCode::kInvalidArgument, "camera: frame " + std::to_string(fi.frame_id),
                         "does not belong to pattern " + std::to_string(k + 1) + " (trigger count or frame id out of step)"};
      last_fault = Fault::kFrameMismatch;
      continue;
    }
    const int depth = hal::bit_depth(fi.format);
    const std::uint64_t id = fi.frame_id;
    Image<std::uint16_t> img;
    // A frame handed on is checked here; to_counts checks its own.
    Status taken = plan.on_frame ? hal::check_frame_bytes(fi, f->bytes()) : hal::to_counts(fi, f->bytes(), img);
    if (taken.ok() && plan.on_frame) taken = plan.on_frame(k, std::move(*f), out.bit_depth == 0 ? depth : out.bit_depth);
    if (!taken.ok()) {
      last_error = taken.error();
      last_fault = or_out_of_memory(Fault::kFrameIncomplete, taken.error());
      if (last_fault == Fault::kOutOfMemory) return fault(last_fault, last_error);
      continue;
    }
    if (out.bit_depth == 0) out.bit_depth = depth;
    run.last_id = id;
    run.have_last = true;
    out.shown.push_back(plan.frames[k]);
    if (!plan.on_frame) out.images.push_back(std::move(img));
    return std::nullopt;
  }
  return fault(last_fault, last_error);
}

}  // namespace

std::variant<std::monostate, FaultError> check_interlocks(hal::StageIo& stage, const std::vector<std::string>& names) {
  const auto have = stage.input_names();
  for (const auto& n : names) {
    if (!has(have, n)) continue;
    auto v = stage.input(n);
    if (!v.ok()) return fault(Fault::kStageIoFailed, v.error());
    if (!*v) {
      const Fault f = n == "door_closed" ? Fault::kDoorOpen : n == "wafer_present" ? Fault::kNoWafer : Fault::kVacuumNotOk;
      return fault(f, Error{ErrorCode::kInvalidArgument, "stage: " + n, "is not active"});
    }
  }
  return std::monostate{};
}

CaptureResult capture(hal::Devices& d, const CapturePlan& plan, const std::atomic<bool>& cancel, const Progress& progress) {
  if (!d.display || !d.camera || !d.trigger)
    return fault(Fault::kHardwareUnavailable, Error{ErrorCode::kNotFound, "hardware", "a capture needs a display, a camera and a trigger"});
  struct Safe {  // every way out: dark, idle, stopped, the wafer free to leave
    hal::Devices& d;
    bool held = false;
    ~Safe() {
      (void)d.trigger->disarm();
      (void)d.camera->stop();
      (void)d.display->dark(1000ms);
      if (held) (void)d.stage->set_output("vacuum", false);
    }
  } safe{d};
  const auto t0 = Clock::now();
  if (d.stage) {
    if (auto r = check_interlocks(*d.stage, plan.interlocks); std::holds_alternative<FaultError>(r)) return std::get<FaultError>(r);
    if (plan.hold_wafer) {
      safe.held = has(d.stage->output_names(), "vacuum");
      if (auto e = hold_wafer(*d.stage, plan.vacuum_timeout)) return *e;
    }
  }
  if (Status s = d.trigger->arm(); !s.ok()) return fault(Fault::kTriggerFailed, s.error());
  if (Status s = d.camera->start(); !s.ok()) return fault(fault_of_start_error(s.error()), s.error());
  const hal::DisplayMode mode = d.display->mode();
  RunState run;
  run.out.shown.reserve(plan.frames.size());
  if (!plan.on_frame) run.out.images.reserve(plan.frames.size());
  // One panel buffer for the whole sequence, filled pattern by pattern.
  std::vector<std::uint8_t> pattern;
  try {
    pattern.resize(static_cast<std::size_t>(mode.width) * static_cast<std::size_t>(mode.height));
  } catch (const std::bad_alloc&) {
    return fault(Fault::kOutOfMemory, Error{ErrorCode::kInternal, "pattern", "out of memory"});
  }
  for (std::size_t k = 0; k < plan.frames.size(); ++k) {
    if (cancel) return fault(Fault::kAbortedByOperator, Error{ErrorCode::kInvalidArgument, "capture", "aborted at pattern " + std::to_string(k + 1)});
    if (d.stage)
      if (auto r = check_interlocks(*d.stage, plan.interlocks); std::holds_alternative<FaultError>(r)) {
        FaultError e = std::get<FaultError>(r);
        if (e.fault != Fault::kStageIoFailed) e.fault = Fault::kInterlockOpenedMidRun;
        return e;
      }
    if (k == 0) fill_pattern_image(plan.frames[k], mode.width, mode.height, plan.precomp_gamma, pattern);
    auto flip = d.display->show({pattern.data(), mode.width, mode.height, static_cast<std::size_t>(mode.width)}, 2000ms);
    if (!flip.ok()) return fault(Fault::kDisplayFailed, flip.error());
    // The settle time counts from the vblank that put the pattern up.
    // The display has its own copy once show() returns: the next pattern
    // is made while this one settles, off the sequence's critical path.
    if (k + 1 < plan.frames.size()) fill_pattern_image(plan.frames[k + 1], mode.width, mode.height, plan.precomp_gamma, pattern);
    std::this_thread::sleep_until(Clock::time_point(std::chrono::duration_cast<Clock::duration>(flip->vblank + plan.settle)));
    if (auto e = take_frame(d, plan, k, cancel, run)) return *e;
    if (progress) progress(k + 1, plan.frames.size());
  }
  run.out.capture_time = Clock::now() - t0;
  return std::move(run.out);
}

std::optional<FaultError> load_sample(hal::Devices& devices, const hal::Sample& sample) {
  if (!devices.simulation) return std::nullopt;
  if (Status s = devices.simulation->place(sample); !s.ok()) return fault(or_out_of_memory(Fault::kInternal, s.error()), s.error());
  return std::nullopt;
}

hal::SampleStage sample_stage(MeasurementKind kind) {
  switch (kind) {
    case MeasurementKind::kPre: return hal::SampleStage::kPre;
    case MeasurementKind::kPost: return hal::SampleStage::kPost;
    case MeasurementKind::kSingle: break;
  }
  return hal::SampleStage::kSingle;
}

std::optional<FaultError> configure_camera(hal::Devices& devices, const hal::CameraSettings& base, const Recipe& recipe) {
  if (!devices.camera) return std::nullopt;
  hal::CameraSettings settings = base;
  settings.exposure_us = recipe.exposure_us;
  if (recipe.gain_db) settings.gain_db = recipe.gain_db;
  if (Status s = devices.camera->configure(settings); !s.ok()) return fault(Fault::kHardwareUnavailable, s.error());
  return std::nullopt;
}

CapturePlan capture_plan(const Recipe& recipe, const hal::DisplayMode& mode, int retries, std::chrono::milliseconds frame_timeout) {
  CapturePlan plan;
  FringeSequence seq = default_sequence(mode.width, mode.height);
  if (!recipe.periods_u_px.empty()) {
    seq.periods_u_px = recipe.periods_u_px;
    seq.periods_v_px = recipe.periods_v_px;
  }
  seq.steps = recipe.steps;
  plan.frames = seq.frames();
  plan.settle = std::chrono::milliseconds(static_cast<int>(recipe.settle_ms));
  plan.retries = retries;
  plan.frame_timeout = frame_timeout;
  return plan;
}

}  // namespace pmd::controller
