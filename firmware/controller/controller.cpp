#include "controller/controller.hpp"

#include "controller/admission.hpp"
#include "controller/daemon_log.hpp"
#include "controller/held_blocks.hpp"
#include "controller/job.hpp"
#include "controller/process_job.hpp"
#include "controller/sequencer.hpp"
#include "controller/tool_state.hpp"
#include "hal/config.hpp"
#include "json/json_fields.hpp"
#include "pipeline/measure.hpp"

namespace pmd::controller {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

// How long the worker waits with nothing to process before it lets the
// held blocks go: wafer after wafer keeps them, an idle tool does not.
constexpr auto kReleaseHeldAfter = 10s;

// The fault of the exception being handled, which escaped a job's `step`:
// memory that ran out (604) or a bug (605). Called inside a catch.
FaultError escaped(const char* step) {
  Error e = error_of_current_exception(step);
  // The fault first: in one call with std::move(e), the argument order is
  // unspecified, and GCC moves e out before it is looked at.
  const Fault f = or_out_of_memory(Fault::kInternal, e);
  return fault(f, std::move(e));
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
  calibrations_ = std::make_unique<Calibrations>(config_.state_dir, tool_optics(devices_, config_.calibration_max_age_days));
  // The simulated tool measures with the simulator's own geometry unless
  // given a calibration: the calibration error is the subject of
  // docs/calibration.md, not of pmdd.
  std::optional<MeasurementGeometry> simulated;
  if (sim_) simulated = MeasurementGeometry{devices_.simulation->camera(), devices_.simulation->screen(), {}, kSimTruthCalibrationId, std::nullopt, {}};
  PMD_TRY(calibrations_->init(config_.calibration, simulated));
  PMD_TRY(put_builtin_recipes(*store_));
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

std::optional<FaultError> Controller::refusal_locked(bool processing_full) const {
  if (stopping_) return fault(Fault::kAbortedByShutdown, Error{ErrorCode::kInvalidArgument, "pmdd", "is shutting down"});
  if (status_.state == State::kError)
    return fault(Fault::kStartWhileNotReady,
                 Error{ErrorCode::kInvalidArgument, "state",
                       "the tool is in error (" + std::to_string(code(status_.last_fault)) + " " + info(status_.last_fault).name + ": " +
                           status_.last_message + "): reset it first"});
  const bool capturing = !capture_queue_.empty() || status_.state == State::kLoading || status_.state == State::kCapturing ||
                         status_.state == State::kAborting;
  if (capturing || processing_full)
    return fault(Fault::kBusy, Error{ErrorCode::kBusy, "state", std::string("a measurement is ") + to_string(status_.state)});
  return std::nullopt;
}

StartOutcome Controller::start(const StartRequest& req) {
  if (auto e = calibrations_->stale()) return admit(fault(Fault::kCalibrationInvalid, std::move(*e)));
  return admit(start_job(*store_, devices_.simulation.get(), req));
}

StartOutcome Controller::verify(const VerifyRequest& req) { return admit(verify_job(*store_, *calibrations_, req)); }

StartOutcome Controller::reprocess(const ReprocessRequest& req) { return admit(reprocess_job(*store_, req)); }

StartOutcome Controller::admit(JobOrFault admitted) {
  if (auto* e = std::get_if<FaultError>(&admitted)) return StartOutcome{0, std::move(*e)};
  auto job = std::get<std::unique_ptr<Job>>(std::move(admitted));
  // A capture takes the sequencer's place; a reprocessing goes straight to
  // the worker's one queue place, so it is refused while a wafer is being
  // captured (that wafer would wait for it) or queued.
  const bool capture = !job->reprocessed_from;
  StartOutcome out;
  {
    std::lock_guard lock(mu_);
    const bool processing_full = !process_queue_.empty() || (capture && processing_busy_ && !config_.overlap);
    if (auto why = refusal_locked(processing_full)) return StartOutcome{0, std::move(why)};
    if (capture && job->calibration_id.empty()) job->use(calibrations_->active());  // the active calibration, as of this start
    auto id = store_->begin_measurement(begin_record(*job));
    if (!id.ok()) return StartOutcome{0, fault(Fault::kStoreWriteFailed, id.error())};
    job->id = *id;
    out.id = *id;
    cancel_ = false;
    transition_locked(capture ? State::kLoading : State::kProcessing);  // taken now, so a second start is busy
    status_.current_id = *id;
    in_flight_.insert(*id);
    (capture ? capture_queue_ : process_queue_).push_back(std::move(job));
  }
  cv_.notify_all();
  if (!capture) bus_.publish(state_event(State::kProcessing, out.id));
  return out;
}

Fault Controller::abort_fault() const {
  std::lock_guard lock(mu_);
  return stopping_ ? Fault::kAbortedByShutdown : Fault::kAbortedByOperator;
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
    if (r.state != RecordState::kRunning && in_flight_.count(id) == 0) return r;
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
  (void)store_->fail_measurement(job.id, aborted ? RecordState::kAborted : RecordState::kFailed, code(e.fault), e.error.message());
  // Every failure in the log, with its code: the record says it too, but
  // the log is where an engineer looks first (and a PLC reads only the code).
  if (aborted)
    log_of(LogComponent::kController)->info("measurement {} of {} aborted ({} {}): {}", job.id, job.request.wafer_id, code(e.fault), info(e.fault).name, e.message());
  else
    log_fault(LogComponent::kController, code(e.fault), job.id,
              fmt::format("measurement {} of {} failed: {}", job.id, job.request.wafer_id, e.message()));
  // A reprocessing touched no hardware and no PLC waits for it: its failure
  // is its measurement's alone. The tool goes back to ready if that was all
  // it did, and keeps its own last fault.
  std::optional<State> next;
  {
    std::lock_guard lock(mu_);
    if (!job.reprocessed_from) {
      status_.last_fault = e.fault;
      status_.last_message = e.error.message();  // the fault's code and name are last_fault's
      next = aborted ? State::kReady : State::kError;
    } else if (status_.state == State::kProcessing && capture_queue_.empty()) {
      next = State::kReady;
    }
  }
  bus_.publish(warning_event(job.id, e.message(), e.fault));
  if (next) set_state(*next, job.id);
  bus_.publish(result_event(job.id, e.fault, e.message()));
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
    try {
      run_capture(*job);
    } catch (const std::exception&) {  // a thread or a buffer that could not be had: the job's fault, not pmdd's end
      fail_capture(*job, escaped("capture"));
      continue;
    }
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
  if (auto e = start_decode(job, plan.frames, job.recipe.keep_raw_frames ? std::optional(store_->spool_dir(job.id)) : std::nullopt,
                            config_.processing_priority, camera_settings_.buffers))
    return fail_capture(job, std::move(*e));
  plan.on_frame = [feed = job.decode.get()](std::size_t k, hal::Frame&& frame, int bit_depth) {
    return feed->push(k, std::move(frame), bit_depth);
  };
  auto result = capture(devices_, plan, cancel_, [&](std::size_t done, std::size_t total) {
    publish_progress(job.id, 80.0 * static_cast<double>(done) / static_cast<double>(total),
                     "capture " + std::to_string(done) + "/" + std::to_string(total));
  });
  if (std::holds_alternative<FaultError>(result)) {
    FaultError e = std::get<FaultError>(result);
    if (e.fault == Fault::kAbortedByOperator) e.fault = abort_fault();
    return fail_capture(job, e);
  }
  job.capture = std::move(std::get<Capture>(result));
}

void Controller::worker_loop() {
  // Processing is the daemon's bulk work: it yields to the sequencer's
  // timing and to the API's answers (docs/decisions.md "Thread
  // priorities"), as the config's processing.scheduling and .nice say.
  // One per worker, reused across wafers of one mask and grid. What it
  // keeps while a new mask is factorized is bounded: the small factors
  // (the uncertainty's coarse grid) stay, a 300 mm one (120 MB) goes
  // before the next is made (docs/decisions.md "Memory").
  IntegrationCache cache(4, FactorConfig{}, std::size_t{64} << 20);
  for (;;) {
    std::unique_ptr<Job> job;
    {
      std::unique_lock lock(mu_);
      const auto ready = [&] { return stopping_ || !process_queue_.empty(); };
      // Idle for a while: the large blocks held for the next wafer's maps
      // go back to the system (controller/held_blocks.hpp).
      if (!cv_.wait_for(lock, kReleaseHeldAfter, ready)) {
        lock.unlock();
        release_held_blocks();
        lock.lock();
        cv_.wait(lock, ready);
      }
      if (process_queue_.empty()) return;
      job = std::move(process_queue_.front());
      process_queue_.pop_front();
      processing_busy_ = true;
    }
    cv_.notify_all();  // the sequencer may hand over the next wafer
    // Each job starts in the class the config asks for: a starvation
    // guard that moved the worker out of the idle class during a busy
    // spell (hal/starvation_guard.hpp) does so for that job only.
    hal::make_bulk_thread(config_.processing_priority);
    job->cache = &cache;
    try {
      run_processing(*job);
    } catch (const std::exception&) {
      fail(*job, escaped("processing"));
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
  bus_.publish(result_event(job.id));
  if (idle) publish_state(State::kDone, job.id);
  settled(job);
}

void Controller::run_processing(Job& job) {
  ProcessingHooks hooks;
  hooks.progress = [this, id = job.id](double percent, const std::string& step) { publish_progress(id, percent, step); };
  hooks.warnings = [this, id = job.id](const std::vector<std::string>& w) { publish_warnings(id, w); };
  hooks.cancelled = [this] { return cancel_.load(); };
  hooks.abort_fault = [this] { return abort_fault(); };
  auto processed = process_job(job, *store_, hooks);
  if (auto* e = std::get_if<FaultError>(&processed)) return fail(job, std::move(*e));
  const ProcessedJob& p = std::get<ProcessedJob>(processed);
  const auto stored = store_->finish_measurement(
      job.id, [&](const fs::path& dir) { return write_job_result(job, p, *store_, dir); }, p.record);
  job.spool.remove();  // linked into the result, or of no use after a failed write
  if (!stored.ok()) return fail(job, store_write_fault(stored.error()));
  publish_result(job);
}

}  // namespace pmd::controller
