#include "controller/controller.hpp"

#include <cmath>

#include <spdlog/spdlog.h>

#include "controller/admission.hpp"
#include "controller/decode_feed.hpp"
#include "controller/job.hpp"
#include "controller/process_job.hpp"
#include "controller/processing.hpp"
#include "controller/sequencer.hpp"
#include "controller/tool_state.hpp"
#include "dataset/dataset.hpp"
#include "dataset/images.hpp"
#include "hal/config.hpp"
#include "json/json_fields.hpp"
#include "metrology/core/limits.hpp"
#include "pipeline/measure.hpp"
#include "pipeline/study.hpp"

namespace pmd::controller {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

Event state_event(State s, std::int64_t id = 0) {
  Event e;
  e.type = Event::Type::kState;
  e.state = s;
  e.measurement_id = id;
  return e;
}

}  // namespace

Controller::Controller(ControllerConfig config) : config_(std::move(config)) {}

Expected<std::unique_ptr<Controller>> Controller::create(ControllerConfig config) {
  if (config.state_dir.empty()) return invalid("state_dir", "is required");
  if (config.hardware.is_null() || config.hardware.empty()) config.hardware = default_sim_hardware();
  std::unique_ptr<Controller> c(new Controller(std::move(config)));
  PMD_TRY(c->init());
  return c;
}

Status Controller::init() {
  PMD_TRY_ASSIGN(devices_, hal::open_devices(config_.hardware));
  StoreOptions so;
  so.quota_bytes = config_.quota_bytes;
  so.interrupted_error_code = code(Fault::kInterrupted);
  PMD_TRY_ASSIGN(store_, Store::open(config_.state_dir, so));
  sim_ = devices_.simulation != nullptr;
  // The config's camera settings, under every recipe's exposure and gain.
  const nlohmann::json* cam = jf::optional_member(config_.hardware, "camera");
  PMD_TRY_ASSIGN(camera_settings_, hal::parse_camera_settings(cam != nullptr ? *cam : nlohmann::json::object(), "hardware.camera"));
  ToolOptics optics;
  optics.max_age_days = config_.calibration_max_age_days;
  if (devices_.camera) optics.sensor_px = {devices_.camera->info().sensor.width, devices_.camera->info().sensor.height};
  if (devices_.display) optics.panel_px = {devices_.display->mode().width, devices_.display->mode().height};
  calibrations_ = std::make_unique<Calibrations>(config_.state_dir, optics);
  // The simulated tool measures with the simulator's own geometry unless
  // given a calibration: the calibration error is the subject of
  // docs/calibration.md, not of pmdd.
  std::optional<MeasurementGeometry> simulated;
  if (sim_) simulated = MeasurementGeometry{devices_.simulation->camera(), devices_.simulation->screen(), {}, kSimTruthCalibrationId, std::nullopt};
  PMD_TRY(calibrations_->init(config_.calibration, simulated));
  // The built-in recipes of the simulated wafers, stored like any other so
  // that a measurement records a name and version.
  for (double d : {200.0, 300.0}) {
    const Recipe r = default_sim_recipe(d);
    PMD_TRY(store_->put_recipe(r.name, recipe_to_json(r).dump(2)));
  }
  {
    std::lock_guard lock(mu_);
    transition_locked(State::kReady);
  }
  sequencer_ = std::thread([this] { sequencer_loop(); });
  worker_ = std::thread([this] { worker_loop(); });
  bus_.publish(state_event(State::kReady));
  return Status::Ok();
}

std::string Controller::calibration_id() const { return calibrations_->active_id(); }

CalibrationOutcome Controller::upload_calibration(const std::string& bytes, const std::string& label, bool activate) {
  return calibrations_->upload(bytes, label, activate, [this] { return activation_refusal(); });
}

CalibrationOutcome Controller::activate_calibration(const std::string& id) {
  return calibrations_->activate(id, [this] { return activation_refusal(); });
}

std::optional<FaultError> Controller::activation_refusal() const {
  std::lock_guard lock(mu_);
  if (in_flight_.empty()) return std::nullopt;
  return fault(Fault::kBusy, Error{ErrorCode::kBusy, "state", "a measurement is in flight: activate when it has ended"});
}

Expected<std::vector<StoredCalibration>> Controller::calibrations() const { return calibrations_->list(); }

Controller::~Controller() {
  shutdown();
  if (sequencer_.joinable()) sequencer_.join();
  if (worker_.joinable()) worker_.join();
  (void)devices_.safe_state();
}

void Controller::shutdown() {
  {
    std::lock_guard lock(mu_);
    stopping_ = true;
  }
  cancel_ = true;
  cv_.notify_all();
}

void Controller::set_state(State s, std::int64_t id) {
  {
    std::lock_guard lock(mu_);
    transition_locked(s);
    if (s == State::kLoading) status_.current_id = id;
  }
  publish_state(s, id);
}

void Controller::transition_locked(State to) {
  if (!allowed(status_.state, to)) {
    ++unexpected_transitions_;
    spdlog::error("state {} -> {} is not in the state table (controller/tool_state.cpp)", to_string(status_.state), to_string(to));
  }
  status_.state = to;
}

std::uint64_t Controller::unexpected_transitions() const {
  std::lock_guard lock(mu_);
  return unexpected_transitions_;
}

void Controller::publish_state(State s, std::int64_t id) {
  Event e;
  e.type = Event::Type::kState;
  e.state = s;
  e.measurement_id = id;
  bus_.publish(e);
}

void Controller::publish_warnings(std::int64_t id, const std::vector<std::string>& warnings) {
  for (const std::string& w : warnings) {
    Event ev;
    ev.type = Event::Type::kWarning;
    ev.measurement_id = id;
    ev.text = w;
    bus_.publish(ev);
  }
}

void Controller::publish_progress(std::int64_t id, double percent, const std::string& step) {
  State s;
  {
    std::lock_guard lock(mu_);
    status_.progress_percent = percent;
    status_.step = step;
    s = status_.state;
  }
  Event e;
  e.type = Event::Type::kProgress;
  e.state = s;
  e.measurement_id = id;
  e.progress_percent = percent;
  e.step = step;
  bus_.publish(e);
}

ToolStatus Controller::status() const {
  std::lock_guard lock(mu_);
  return status_;
}

std::optional<FaultError> Controller::refusal_locked(bool processing_full) const {
  if (stopping_) return fault(Fault::kAbortedByShutdown, Error{ErrorCode::kInvalidArgument, "pmdd", "is shutting down"});
  if (status_.state == State::kError)
    return fault(Fault::kStartWhileNotReady, Error{ErrorCode::kInvalidArgument, "state", "the tool is in error (" + status_.last_message + "): reset it first"});
  const bool capturing = !capture_queue_.empty() || status_.state == State::kLoading || status_.state == State::kCapturing ||
                         status_.state == State::kAborting;
  if (capturing || processing_full)
    return fault(Fault::kBusy, Error{ErrorCode::kBusy, "state", std::string("a measurement is ") + to_string(status_.state)});
  return std::nullopt;
}

StartOutcome Controller::start(const StartRequest& req) {
  JobOrFault job = start_job(*store_, devices_.simulation.get(), req);
  if (auto* e = std::get_if<FaultError>(&job)) return StartOutcome{0, std::move(*e)};
  return enqueue_capture(std::get<std::unique_ptr<Job>>(std::move(job)));
}

StartOutcome Controller::verify(const VerifyRequest& req) {
  JobOrFault job = verify_job(*store_, *calibrations_, req);
  if (auto* e = std::get_if<FaultError>(&job)) return StartOutcome{0, std::move(*e)};
  return enqueue_capture(std::get<std::unique_ptr<Job>>(std::move(job)));
}

StartOutcome Controller::enqueue_capture(std::unique_ptr<Job> job) {
  StartOutcome out;
  {
    std::lock_guard lock(mu_);
    if (auto why = refusal_locked(!process_queue_.empty() || (processing_busy_ && !config_.overlap))) {
      out.error = std::move(why);
      return out;
    }
    if (job->calibration_id.empty()) job->use(calibrations_->active());  // the active calibration, as of this start
    auto id = store_->begin_measurement(begin_record(*job));
    if (!id.ok()) {
      out.error = fault(Fault::kStoreWriteFailed, id.error());
      return out;
    }
    job->id = *id;
    out.id = *id;
    cancel_ = false;
    transition_locked(State::kLoading);  // taken now, so a second start is busy
    status_.current_id = *id;
    in_flight_.insert(*id);
    capture_queue_.push_back(std::move(job));
  }
  cv_.notify_all();
  return out;
}

StartOutcome Controller::reprocess(const ReprocessRequest& req) {
  StartOutcome out;
  JobOrFault admitted = reprocess_job(*store_, req);
  if (auto* e = std::get_if<FaultError>(&admitted)) return StartOutcome{0, std::move(*e)};
  auto job = std::get<std::unique_ptr<Job>>(std::move(admitted));
  {
    std::lock_guard lock(mu_);
    // It takes the worker's one queue place, so it is refused while a wafer
    // is being captured (that wafer would wait for it) or queued.
    if (auto why = refusal_locked(!process_queue_.empty())) {
      out.error = std::move(why);
      return out;
    }
    auto id = store_->begin_measurement(begin_record(*job));
    if (!id.ok()) {
      out.error = fault(Fault::kStoreWriteFailed, id.error());
      return out;
    }
    job->id = *id;
    out.id = *id;
    cancel_ = false;
    transition_locked(State::kProcessing);
    status_.current_id = *id;
    in_flight_.insert(*id);
    process_queue_.push_back(std::move(job));
  }
  cv_.notify_all();
  bus_.publish(state_event(State::kProcessing, out.id));
  return out;
}

Status Controller::abort() {
  std::lock_guard lock(mu_);
  if (status_.state != State::kLoading && status_.state != State::kCapturing && status_.state != State::kProcessing && capture_queue_.empty())
    return Status::Ok();
  cancel_ = true;
  cv_.notify_all();
  return Status::Ok();
}

Status Controller::reset_error() {
  {
    std::lock_guard lock(mu_);
    if (status_.state != State::kError) return Status::Ok();
    status_.last_fault = Fault::kNone;
    status_.last_message.clear();
  }
  set_state(State::kReady);
  return Status::Ok();
}

Expected<MeasurementRecord> Controller::wait(std::int64_t id, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    PMD_TRY_ASSIGN(MeasurementRecord r, store_->get(id));
    std::unique_lock lock(mu_);
    // The record is final before the state moves on (durable first), so a
    // caller that acts on the state, e.g. resets an error, waits for both.
    if (r.state != "running" && in_flight_.count(id) == 0) return r;
    if (Clock::now() >= deadline) return Error{ErrorCode::kTimeout, "measurement " + std::to_string(id), "still running"};
    cv_.wait_for(lock, 50ms);
  }
}

void Controller::fail_capture(Job& job, FaultError e) {
  (void)devices_.safe_state();
  fail(job, std::move(e));
}

void Controller::fail(Job& job, FaultError e) {
  // The decoding thread first (it may still be writing kept frames), then
  // what it wrote.
  job.decode.reset();
  job.spool.remove();
  const bool aborted = e.fault == Fault::kAbortedByOperator || e.fault == Fault::kAbortedByShutdown;
  (void)store_->fail_measurement(job.id, aborted ? "aborted" : "failed", code(e.fault), e.error.message());
  // Every failure in the log, with its code: the record says it too, but
  // the log is where an engineer looks first (and a PLC reads only the code).
  if (aborted)
    spdlog::info("measurement {} of {} aborted ({} {}): {}", job.id, job.request.wafer_id, code(e.fault), info(e.fault).name, e.message());
  else
    spdlog::warn("measurement {} of {} failed ({} {}): {}", job.id, job.request.wafer_id, code(e.fault), info(e.fault).name, e.message());
  // A reprocessing touched no hardware and no PLC waits for it: its failure
  // is its measurement's alone. The tool goes back to ready if that was all
  // it did, and keeps its own last fault.
  std::optional<State> next;
  {
    std::lock_guard lock(mu_);
    if (!job.reprocessed_from) {
      status_.last_fault = e.fault;
      status_.last_message = e.message();
      next = aborted ? State::kReady : State::kError;
    } else if (status_.state == State::kProcessing && capture_queue_.empty()) {
      next = State::kReady;
    }
  }
  Event ev;
  ev.type = Event::Type::kWarning;
  ev.measurement_id = job.id;
  ev.fault = e.fault;
  ev.text = e.message();
  bus_.publish(ev);
  if (next) set_state(*next, job.id);
  // Every end is a result event, as a success is: watchers learn the
  // record is final without polling.
  Event end;
  end.type = Event::Type::kResult;
  end.measurement_id = job.id;
  end.fault = e.fault;
  end.text = e.message();
  bus_.publish(end);
  settled(job);
}

void Controller::settled(const Job& job) {
  {
    std::lock_guard lock(mu_);
    in_flight_.erase(job.id);
  }
  cv_.notify_all();
}

void Controller::sequencer_loop() {
  for (;;) {
    std::unique_ptr<Job> job;
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || !capture_queue_.empty(); });
      if (capture_queue_.empty()) return;  // stopping, nothing queued
      job = std::move(capture_queue_.front());
      capture_queue_.pop_front();
    }
    run_capture(*job);
    if (job->capture.shown.empty()) continue;  // failed: fail() said why
    {
      // Hand over; the queue holds one job, so capture waits for a worker
      // that is two wafers behind (bounded memory).
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || process_queue_.empty(); });
      if (stopping_) {
        lock.unlock();
        fail(*job, fault(Fault::kAbortedByShutdown, Error{ErrorCode::kInvalidArgument, "pmdd", "stopped before processing"}));
        continue;
      }
      process_queue_.push_back(std::move(job));
      transition_locked(State::kProcessing);
    }
    cv_.notify_all();
    bus_.publish(state_event(State::kProcessing));
  }
}

void Controller::run_capture(Job& job) {
  set_state(State::kLoading, job.id);
  publish_progress(job.id, 0, "loading");
  const hal::Sample sample{job.request.wafer_id, sample_stage(job.kind), static_cast<std::uint64_t>(job.id), job.sphere};
  if (auto e = load_sample(devices_, sample)) return fail_capture(job, std::move(*e));
  if (auto e = configure_camera(devices_, camera_settings_, job.recipe)) return fail_capture(job, std::move(*e));
  set_state(State::kCapturing, job.id);
  CapturePlan plan = capture_plan(job.recipe, devices_.display ? devices_.display->mode() : hal::DisplayMode{}, config_.frame_retries,
                                  config_.frame_timeout);
  // Frames are decoded as they come: a group of steps is folded and let
  // go once complete, so the capture never holds all 48 (221 MB at
  // 1920 x 1200). Frames the recipe keeps are written to the spool first,
  // by the same thread, one at a time.
  DecodeFeed::Keep keep;
  if (job.recipe.keep_raw_frames) {
    job.spool.dir = store_->spool_dir(job.id);
    std::error_code ec;
    fs::remove_all(job.spool.dir, ec);
    fs::create_directories(job.spool.dir, ec);
    if (ec) return fail_capture(job, fault(Fault::kStoreWriteFailed, Error{ErrorCode::kIo, job.spool.dir.string(), ec.message()}));
    keep = [dir = job.spool.dir](std::size_t k, ImageView<std::uint16_t> image, int bit_depth) {
      return write_frame_png(dir / kept_frame_name(k), image, bit_depth);
    };
  }
  // The frames are decoded in the camera's buffers where they can be
  // (DecodeFeed), so the feed is told the size of the camera's pool.
  job.decode = std::make_unique<DecodeFeed>(plan.frames, job.screen.width_px, job.screen.height_px,
                                            process_options(job.recipe).decode, config_.processing_priority, camera_settings_.buffers,
                                            std::move(keep));
  plan.on_frame = [feed = job.decode.get()](std::size_t k, hal::Frame&& frame, int bit_depth) {
    return feed->push(k, std::move(frame), bit_depth);
  };
  auto result = capture(devices_, plan, cancel_, [&](std::size_t done, std::size_t total) {
    publish_progress(job.id, 80.0 * static_cast<double>(done) / static_cast<double>(total),
                     "capture " + std::to_string(done) + "/" + std::to_string(total));
  });
  if (std::holds_alternative<FaultError>(result)) {
    FaultError e = std::get<FaultError>(result);
    bool stopping;
    {
      std::lock_guard lock(mu_);
      stopping = stopping_;
    }
    if (e.fault == Fault::kAbortedByOperator && stopping) e.fault = Fault::kAbortedByShutdown;
    return fail_capture(job, e);
  }
  job.capture = std::move(std::get<Capture>(result));
}

void Controller::worker_loop() {
  // Processing is the daemon's bulk work: it yields to the sequencer's
  // timing and to the API's answers (docs/decisions.md "Thread
  // priorities"), as the config's processing.scheduling and .nice say.
  hal::make_bulk_thread(config_.processing_priority);
  IntegrationCache cache;  // one per worker, reused across wafers of one mask and grid
  for (;;) {
    std::unique_ptr<Job> job;
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || !process_queue_.empty(); });
      if (process_queue_.empty()) return;
      job = std::move(process_queue_.front());
      process_queue_.pop_front();
      processing_busy_ = true;
    }
    cv_.notify_all();  // the sequencer may hand over the next wafer
    job->cache = &cache;
    try {
      run_processing(*job);
    } catch (const std::bad_alloc&) {
      fail(*job, fault(Fault::kOutOfMemory, Error{ErrorCode::kInternal, "processing", "out of memory"}));
    } catch (const std::exception& ex) {
      fail(*job, fault(Fault::kInternal, Error{ErrorCode::kInternal, "processing", ex.what()}));
    }
    {
      std::lock_guard lock(mu_);
      processing_busy_ = false;
    }
    cv_.notify_all();
  }
}

// A result stored: counted, announced, and the tool done when nothing
// else waits.
void Controller::publish_result(Job& job) {
  // The count and the state change in one step, so that a status that
  // shows this result never still says processing (the PLC's DONE bit and
  // its state register are read from one status).
  bool idle;
  {
    std::lock_guard lock(mu_);
    ++status_.results;
    status_.last_result_id = static_cast<std::uint64_t>(job.id);
    idle = capture_queue_.empty() && (status_.state == State::kProcessing);
    if (idle) transition_locked(State::kDone);
  }
  Event ev;
  ev.type = Event::Type::kResult;
  ev.measurement_id = job.id;
  ev.progress_percent = 100;
  bus_.publish(ev);
  if (idle) publish_state(State::kDone, job.id);
  settled(job);
}

void Controller::run_processing(Job& job) {
  ProcessingHooks hooks;
  hooks.progress = [this, id = job.id](double percent, const std::string& step) { publish_progress(id, percent, step); };
  hooks.warnings = [this, id = job.id](const std::vector<std::string>& w) { publish_warnings(id, w); };
  hooks.cancelled = [this] { return cancel_.load(); };
  hooks.abort_fault = [this] {
    std::lock_guard lock(mu_);
    return stopping_ ? Fault::kAbortedByShutdown : Fault::kAbortedByOperator;
  };
  auto processed = process_job(job, *store_, hooks);
  if (auto* e = std::get_if<FaultError>(&processed)) return fail(job, std::move(*e));
  const ProcessedJob& p = std::get<ProcessedJob>(processed);
  const auto stored = store_->finish_measurement(
      job.id, [&](const fs::path& dir) { return write_job_result(job, p, *store_, dir); }, p.record);
  job.spool.remove();  // linked into the result, or of no use after a failed write
  if (!stored.ok()) {
    return fail(job, fault(stored.error().code == ErrorCode::kNoSpace ? Fault::kDiskFull : Fault::kStoreWriteFailed, stored.error()));
  }
  publish_result(job);
}

}  // namespace pmd::controller
