// The engine of pmdd, as an in-process API: the gRPC service,
// the PLC server and the tests drive it. It owns the hardware (hal), the
// store and the event bus; one sequencer thread captures, one worker
// processes, so processing of wafer N overlaps the capture of wafer N+1
// (unless `overlap` is off). Every failure of a wafer is a numbered Fault
// on that measurement; none takes the daemon down.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <variant>
#include <vector>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "controller/calibration_fit.hpp"
#include "controller/calibrations.hpp"
#include "controller/daemon_config.hpp"
#include "controller/events.hpp"
#include "controller/faults.hpp"
#include "controller/recipe.hpp"
#include "controller/store.hpp"
#include "dataset/calibration_file.hpp"
#include "hal/config.hpp"
#include "hal/registry.hpp"
#include "hal/thread_priority.hpp"
#include "metrology/analysis/verification.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"
#include "metrology/reconstruction/uncertainty.hpp"

namespace pmd {
struct ProcessOptions;
struct MeasurementResult;
struct QualityReport;
}  // namespace pmd

namespace pmd::controller {

struct ResultToStore;  // controller/processing.hpp
struct Job;            // controller/job.hpp

struct StartRequest {
  std::string wafer_id, lot;
  int slot = 0;
  std::optional<MeasurementKind> kind;  // unset: the recipe's
  std::string recipe;                   // empty: the built-in recipe of a sim wafer
  std::optional<int> recipe_version;    // unset: the latest
  // A repeatability study (docs/analysis.md "Repeatability studies"): the
  // earlier done measurements of this wafer, kind and recipe; this one is
  // the study's last member, and its result holds the study (study/).
  std::vector<std::int64_t> study_of;
};

// Processing a stored measurement's raw frames again (its recipe kept
// them) with another recipe or recipe version: a new measurement of the
// same wafer and kind, with the calibration the frames were taken with.
struct ReprocessRequest {
  std::int64_t id = 0;                // the done measurement whose frames are used
  std::string recipe;                 // empty: the recipe name it ran with
  std::optional<int> recipe_version;  // unset: the latest of that name
};

// Calibration step 5 on the tool (the API's Calibration.Verify,
// docs/calibration.md): the reference sphere on the support pins measured
// with a calibration and judged against its nominal radius. A measurement
// like any other (wafer id "reference-sphere", kind single), stored with
// verification.json and sphere_residual.tif beside its maps; its judgement
// is the verdict. On the simulated tool the call places the sphere.
struct VerifyRequest {
  std::string calibration_id;    // empty: the active one
  double radius_mm = 0;          // nominal; > 0 concave (DESIGN.md's curvature sign)
  double aperture_mm = 0;        // the reflecting diameter that is reconstructed
  double nominal_z_mm = 0;       // its apex over the support plane
  double grid_mm = 0;            // 0: the recipe's
  double edge_exclusion_mm = 0;  // 0: the recipe's
  SphereTolerance tolerance;
  std::string recipe;            // fringes, exposure, settle; empty: the built-in "sim-300"
};
inline constexpr const char* kReferenceSphereWaferId = "reference-sphere";

struct StartOutcome {
  std::int64_t id = 0;
  std::optional<FaultError> error;
  bool ok() const { return !error; }
};

struct ToolStatus {
  State state = State::kIdle;
  Fault last_fault = Fault::kNone;
  std::string last_message;  // last_fault's error ("field: reason"), without its code and name
  std::int64_t current_id = 0;      // the measurement being captured
  double progress_percent = 0;
  std::string step;                 // of the last progress ("capture 12/48", "decode and reconstruct", ...)
  std::uint64_t results = 0;        // results made durable since start
  std::uint64_t last_result_id = 0;
  // The active calibration may be used now (the PLC's CALIBRATION_VALID);
  // else why not (stale: older than calibration_max_age_days).
  bool calibration_valid = true;
  std::string calibration_problem;
};

class Controller {
 public:
  static Expected<std::unique_ptr<Controller>> create(ControllerConfig config);
  ~Controller();  // aborts what runs, joins, leaves the hardware safe
  Controller(const Controller&) = delete;
  Controller& operator=(const Controller&) = delete;

  StartOutcome start(const StartRequest& request);
  // Queues the reprocessing for the worker; no hardware is touched, and a
  // capture may start while it runs. Refused (kBusy) while a wafer is being
  // captured or waits for the worker, while the tool is in error, or when
  // the measurement is not done or kept no frames (kNoRawFrames).
  StartOutcome reprocess(const ReprocessRequest& request);
  // Starts a verification; refused as start() is (busy, error), with 410
  // naming the field for a sphere or tolerance out of range and 304 / 305
  // for a calibration that is unknown, stale or another tool's. The result
  // directory's verification.json has the verdict once it is done.
  StartOutcome verify(const VerifyRequest& request);
  Status abort();        // the running capture (and the queued processing stops at its next checkpoint)
  Status reset_error();  // error -> ready
  ToolStatus status() const;
  // State changes made that the state table does not have (each logged as
  // an error): 0 unless the controller has a defect.
  std::uint64_t unexpected_transitions() const;
  std::shared_ptr<Subscription> subscribe(std::size_t capacity = 256) { return bus_.subscribe(capacity); }
  // Blocks until measurement `id` is done, failed or aborted (or the timeout)
  // and the controller has settled after it: its state already says so.
  Expected<MeasurementRecord> wait(std::int64_t id, std::chrono::milliseconds timeout);
  Store& store() { return *store_; }
  // The calibration measurements record ("sim-truth" on the simulated tool
  // without a calibration file), whether every device is simulated, and
  // the config the controller was made with.
  std::string calibration_id() const;

  // Calibration files (docs/config.md "Calibration"). Upload: validates
  // (304, 305) and stores the bytes by their SHA-256, then activates them
  // if asked. Activate: refused while a measurement is in flight (405);
  // measurements started after it use it (each keeps the geometry it
  // started with), and it stays active across restarts.
  CalibrationOutcome upload_calibration(const std::string& bytes, const std::string& label, bool activate);
  CalibrationOutcome activate_calibration(const std::string& id);
  // The stored calibrations, newest first, and the config's file when it
  // is the active one and was never uploaded.
  Expected<std::vector<StoredCalibration>> calibrations() const;
  CalibrationStore& calibration_store() { return calibrations_->store(); }
  // Calibration.Fit (calibration_fit.cpp): the screen fitted from the
  // capture-only views and stored, not active. 412 naming view_ids[k] or
  // camera_json for a view or camera that cannot be used, 308 for a fit
  // that fails, 304 / 305 when the result does not fit this tool.
  std::variant<FitOutcome, FaultError> fit_calibration(const FitRequest& request);
  bool simulated() const { return sim_; }
  const ControllerConfig& config() const { return config_; }
  hal::Devices& devices() { return devices_; }
  // Stops accepting starts; the running measurement is aborted (shutdown).
  void shutdown();
  // A test hook (pmdd's PMDD_TEST_HOOKS=wedge, SIGUSR2): holds the
  // controller's lock from a thread of its own and never gives it back, as
  // a control thread stuck in a defect would, so that status() blocks and
  // the systemd watchdog stops being fed. The process must then be killed.
  void wedge_for_test();

 private:
  explicit Controller(ControllerConfig config);
  Status init();
  void sequencer_loop();
  void worker_loop();
  void run_capture(Job& job);
  void run_processing(Job& job);
  void publish_result(Job& job);
  // What a cancelled run is: the operator's abort, or pmdd stopping.
  Fault abort_fault() const;
  void fail(Job& job, FaultError error);          // a processing failure: the hardware is not touched
  void fail_capture(Job& job, FaultError error);  // the hardware made safe first
  void settled(const Job& job);
  void set_state(State s, std::int64_t id = 0);
  // Every change of status_.state (mu_ held), checked against the state
  // table (controller/tool_state.hpp).
  void transition_locked(State to);
  void publish_state(State s, std::int64_t id);  // the event only
  void publish_progress(std::int64_t id, double percent, const std::string& step);
  // One warning event of measurement `id` per line (the processing's own, the stress step's).
  void publish_warnings(std::int64_t id, const std::vector<std::string>& warnings);
  // 405 busy while a measurement is in flight (a calibration activated now would change none of them).
  std::optional<FaultError> activation_refusal() const;
  // Why no new measurement is taken now (mu_ held): pmdd stopping, the
  // tool in error, a wafer being captured, or `processing_full`.
  std::optional<FaultError> refusal_locked(bool processing_full) const;
  // An admitted job (controller/admission.hpp) recorded and queued: a
  // capture for the sequencer (taking the active calibration's geometry
  // when it has none), a reprocessing for the worker; or why not now.
  StartOutcome admit(std::variant<std::unique_ptr<Job>, FaultError> admitted);

  ControllerConfig config_;
  hal::Devices devices_;
  std::unique_ptr<Store> store_;
  // Mutable: publishing is thread-safe and changes no state of the
  // controller, so status() may announce a calibration that went stale.
  mutable EventBus bus_;
  std::unique_ptr<Calibrations> calibrations_;  // made in init(), once the devices say what a calibration must fit
  bool sim_ = false;
  hal::CameraSettings camera_settings_;  // the config's (hal::parse_camera_settings), parsed once in init()

  mutable std::mutex mu_;
  std::condition_variable cv_;
  ToolStatus status_;
  std::deque<std::unique_ptr<Job>> capture_queue_;   // at most 1
  std::deque<std::unique_ptr<Job>> process_queue_;   // at most 1 (bounded: the sequencer waits)
  bool processing_busy_ = false;
  std::set<std::int64_t> in_flight_;  // started, not yet settled (record final and state set)
  bool stopping_ = false;
  std::uint64_t unexpected_transitions_ = 0;
  std::atomic<bool> cancel_{false};
  mutable std::atomic<bool> stale_reported_{false};  // the warning event of a calibration gone stale, once
  std::thread sequencer_, worker_;
};

}  // namespace pmd::controller
