#include "controller/controller.hpp"

#include <cctype>
#include <cmath>

#include <spdlog/spdlog.h>

#include "controller/decode_feed.hpp"
#include "controller/processing.hpp"
#include "controller/sequencer.hpp"
#include "controller/sim_wafer.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "dataset/files.hpp"
#include "dataset/images.hpp"
#include "hal/config.hpp"
#include "hal/sim/backend.hpp"
#include "hal/sim/world.hpp"
#include "json/json_fields.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/core/limits.hpp"
#include "pipeline/dies.hpp"
#include "pipeline/measure.hpp"
#include "pipeline/quality.hpp"
#include "pipeline/result_io.hpp"
#include "pipeline/stress.hpp"
#include "pipeline/study.hpp"

namespace pmd::controller {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

std::int64_t unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

Event state_event(State s, std::int64_t id = 0) {
  Event e;
  e.type = Event::Type::kState;
  e.state = s;
  e.measurement_id = id;
  return e;
}

struct LoadedRecipe {
  Recipe recipe;
  int version = 0;
};

// A stored recipe version (unset: the latest), parsed and validated.
std::variant<LoadedRecipe, FaultError> load_recipe(Store& store, const std::string& name, std::optional<int> version) {
  auto stored = store.get_recipe(name, version);
  if (!stored.ok()) return fault(stored.error().code == ErrorCode::kNotFound ? Fault::kRecipeNotFound : Fault::kStoreCorrupt, stored.error());
  auto doc = jf::parse_json_text(stored->json_text, "recipe " + name);
  if (!doc.ok()) return fault(Fault::kRecipeInvalid, doc.error());
  auto recipe = recipe_from_json(*doc);
  if (!recipe.ok()) return fault(Fault::kRecipeInvalid, recipe.error());
  return LoadedRecipe{std::move(*recipe), stored->version};
}

// The raw frames as a pmd-dataset/1 (docs/dataset-format.md)
// beside the maps, so that pmdd can reprocess them and `pmd-lab process`
// can read the result directory offline.
Dataset raw_frames_dataset(const CameraModel& camera, const ScreenModel& screen, const ProcessOptions& o, const Capture& c,
                           const std::vector<std::string>& files) {
  Dataset ds;
  ds.camera = camera;
  ds.screen = screen;
  ds.bit_depth = c.bit_depth;
  ds.wafer = WaferInfo{o.diameter_mm, o.seed_z_mm, o.seed_x_mm, o.seed_y_mm};
  for (std::size_t k = 0; k < c.shown.size(); ++k) ds.frames.push_back({c.shown[k], files[k]});
  return ds;
}

// A hard link when source and target share a file system (the frames of a
// reprocessing are those of its source, byte for byte), else a copy.
Status link_or_copy(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  fs::create_hard_link(from, to, ec);
  if (!ec) return Status::Ok();
  fs::copy_file(from, to, ec);
  if (ec) return Error{ec == std::errc::no_space_on_device ? ErrorCode::kNoSpace : ErrorCode::kIo, to.string(), ec.message()};
  return Status::Ok();
}

}  // namespace

struct Controller::Job {
  std::int64_t id = 0;
  StartRequest request;
  MeasurementKind kind = MeasurementKind::kSingle;
  Recipe recipe;
  int recipe_version = 0;
  std::optional<SimWafer> sim_wafer;
  // A verification (Controller::verify): the sphere and its tolerances, and
  // the calibration file judged ("" for the simulator's own geometry).
  std::optional<SimSphere> sphere;
  SphereTolerance tolerance;
  std::string calibration_file;
  std::optional<std::int64_t> pre_id;
  // A repeatability study's earlier members (StartRequest::study_of).
  std::vector<std::int64_t> study_of;
  // The geometry the frames are processed with: the controller's for a
  // capture, the stored frames' own for a reprocessing.
  CameraModel camera;
  ScreenModel screen;
  ScreenPoseSigma screen_sigma;  // the calibration's, for the correlated uncertainty term
  std::string calibration_id;
  void use(const MeasurementGeometry& g) {
    camera = g.camera;
    screen = g.screen;
    screen_sigma = g.screen_sigma;
    calibration_id = g.calibration_id;
    if (g.file) calibration_file = g.file->string();
  }
  // A reprocessing: the measurement whose raw frames (a pmd-dataset/1 in
  // its result directory) the worker loads instead of a capture.
  std::optional<std::int64_t> reprocessed_from;
  std::optional<Dataset> frames_dataset;
  fs::path frames_dir;
  Capture capture;
  // The frames' decode during the capture.
  std::unique_ptr<DecodeFeed> decode;
  // Kept raw frames, written there as they come (Store::spool_dir) and
  // linked into the result; removed with the job, whatever its end.
  struct Spool {
    fs::path dir;
    // Before the record is final (a waiter then finds no spool); the
    // destructor is the backstop.
    void remove() {
      std::error_code ec;
      if (!dir.empty()) fs::remove_all(dir, ec);
      dir.clear();
    }
    ~Spool() { remove(); }
  } spool;
  IntegrationCache* cache = nullptr;
};

namespace {

// A kept frame's file name in the spool and under the result's frames/.
std::string kept_frame_name(std::size_t k) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%03zu.png", k);
  return name;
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
  auto world = hal::sim::world_of(devices_);
  sim_ = world != nullptr;
  ToolOptics optics;
  optics.max_age_days = config_.calibration_max_age_days;
  if (devices_.camera) optics.sensor_px = {devices_.camera->info().sensor.width, devices_.camera->info().sensor.height};
  if (devices_.display) optics.panel_px = {devices_.display->mode().width, devices_.display->mode().height};
  calibrations_ = std::make_unique<Calibrations>(config_.state_dir, optics);
  // The simulated tool measures with the simulator's own geometry unless
  // given a calibration: the calibration error is the subject of
  // docs/calibration.md, not of pmdd.
  std::optional<MeasurementGeometry> simulated;
  if (sim_) simulated = MeasurementGeometry{world->scene().camera, world->scene().screen, {}, kSimTruthCalibrationId, std::nullopt};
  PMD_TRY(calibrations_->init(config_.calibration, simulated));
  // The built-in recipes of the simulated wafers, stored like any other so
  // that a measurement records a name and version.
  for (double d : {200.0, 300.0}) {
    const Recipe r = default_sim_recipe(d);
    PMD_TRY(store_->put_recipe(r.name, recipe_to_json(r).dump(2)));
  }
  status_.state = State::kReady;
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
    status_.state = s;
    if (s == State::kLoading) status_.current_id = id;
  }
  publish_state(s, id);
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
  StartOutcome out;
  auto refuse = [&](Fault f, Error e) {
    out.error = fault(f, std::move(e));
    return out;
  };
  if (Status st = validate_wafer_id(req.wafer_id); !st.ok()) return refuse(Fault::kWaferIdInvalid, st.error());
  if (Status st = validate_lot(req.lot); !st.ok()) return refuse(Fault::kLotOrSlotInvalid, st.error());
  if (Status st = validate_slot(req.slot); !st.ok()) return refuse(Fault::kLotOrSlotInvalid, st.error());
  auto job = std::make_unique<Job>();
  job->request = req;
  job->sim_wafer = parse_sim_wafer_id(req.wafer_id);
  std::string name = req.recipe;
  if (name.empty()) {
    if (!job->sim_wafer) return refuse(Fault::kRecipeNotFound, invalid("recipe", "no recipe given"));
    name = default_sim_recipe(job->sim_wafer->diameter_mm).name;
  }
  auto loaded = load_recipe(*store_, name, req.recipe_version);
  if (auto* e = std::get_if<FaultError>(&loaded)) {
    out.error = std::move(*e);
    return out;
  }
  job->recipe = std::move(std::get<LoadedRecipe>(loaded).recipe);
  job->recipe_version = std::get<LoadedRecipe>(loaded).version;
  job->kind = req.kind.value_or(job->recipe.kind);
  if (job->kind == MeasurementKind::kPost) {
    auto pre = store_->latest_pre(req.wafer_id);
    if (!pre.ok()) return refuse(Fault::kStoreCorrupt, pre.error());
    if (!*pre) return refuse(Fault::kNoPreMeasurement, invalid("wafer_id", "no pre measurement of \"" + req.wafer_id + "\" is stored"));
    job->pre_id = (*pre)->id;
    // Refused before the capture, not after it; the worker checks again
    // with the pre as it reads it.
    auto summary = jf::read_json_file(store_->result_dir(*job->pre_id) / "summary.json");
    if (!summary.ok()) return refuse(Fault::kNoPreMeasurement, summary.error());
    if (auto e = pre_pairing_refusal(*summary, *job->pre_id, job->recipe)) {
      out.error = std::move(*e);
      return out;
    }
  }
  if (!req.study_of.empty()) {
    if (auto e = study_refusal(req.study_of, req.wafer_id, to_string(job->kind), job->recipe.name, job->recipe_version)) {
      out.error = std::move(*e);
      return out;
    }
    job->study_of = req.study_of;
  }
  return enqueue_capture(std::move(job), true);
}

std::optional<FaultError> Controller::study_refusal(const std::vector<std::int64_t>& ids, const std::string& wafer_id,
                                                    const std::string& kind, const std::string& recipe, int recipe_version) {
  auto refuse = [](const std::string& reason) { return fault(Fault::kStudyInvalid, invalid("study_of", reason)); };
  const int count = static_cast<int>(ids.size()) + 1;
  if (count < kMinStudyCount || count > kMaxStudyCount)
    return refuse("a study has " + std::to_string(kMinStudyCount) + " .. " + std::to_string(kMaxStudyCount) + " members, this one " +
                  std::to_string(count));
  std::set<std::int64_t> seen;
  for (std::int64_t id : ids) {
    if (!seen.insert(id).second) return refuse("measurement " + std::to_string(id) + " is named twice");
    auto rec = store_->get(id);
    if (!rec.ok()) return refuse("measurement " + std::to_string(id) + ": " + rec.error().message());
    if (rec->state != "done") return refuse("measurement " + std::to_string(id) + " is " + rec->state + ", not done");
    // One recipe version: the same grid, resolution and analysis for every member.
    if (rec->wafer_id != wafer_id || rec->kind != kind || rec->recipe_name != recipe || rec->recipe_version != recipe_version)
      return refuse("measurement " + std::to_string(id) + " is a " + rec->kind + " of wafer '" + rec->wafer_id + "' with recipe '" +
                    rec->recipe_name + "' v" + std::to_string(rec->recipe_version) + ", not a " + kind + " of '" + wafer_id + "' with '" +
                    recipe + "' v" + std::to_string(recipe_version));
  }
  return std::nullopt;
}

StartOutcome Controller::enqueue_capture(std::unique_ptr<Job> job, bool active_geometry) {
  StartOutcome out;
  const StartRequest& req = job->request;
  {
    std::lock_guard lock(mu_);
    if (auto why = refusal_locked(!process_queue_.empty() || (processing_busy_ && !config_.overlap))) {
      out.error = std::move(why);
      return out;
    }
    if (active_geometry) job->use(calibrations_->active());  // the active calibration, as of this start
    MeasurementRecord rec;
    rec.wafer_id = req.wafer_id;
    rec.lot = req.lot;
    rec.slot = req.slot;
    rec.kind = to_string(job->kind);
    rec.recipe_name = job->recipe.name;
    rec.recipe_version = job->recipe_version;
    rec.calibration_id = job->calibration_id;
    rec.started_unix_ms = unix_ms();
    rec.pre_id = job->pre_id;
    auto id = store_->begin_measurement(rec);
    if (!id.ok()) {
      out.error = fault(Fault::kStoreWriteFailed, id.error());
      return out;
    }
    job->id = *id;
    out.id = *id;
    cancel_ = false;
    status_.state = State::kLoading;  // taken now, so a second start is busy
    status_.current_id = *id;
    in_flight_.insert(*id);
    capture_queue_.push_back(std::move(job));
  }
  cv_.notify_all();
  return out;
}

StartOutcome Controller::verify(const VerifyRequest& req) {
  StartOutcome out;
  auto refuse = [&](Fault f, Error e) {
    out.error = fault(f, std::move(e));
    return out;
  };
  // The request first: nothing is touched for a sphere out of range.
  if (Status s = validate_sphere_reference(req.radius_mm, req.tolerance); !s) {
    Error e = s.error();
    if (e.field == "nominal_radius_mm") e.field = "radius_mm";
    return refuse(Fault::kReferenceInvalid, e);
  }
  if (!std::isfinite(req.aperture_mm) || req.aperture_mm < 25 || req.aperture_mm > limits::kMaxDiameterMm)
    return refuse(Fault::kReferenceInvalid, invalid("aperture_mm", "must be 25 .. " + std::to_string(static_cast<int>(limits::kMaxDiameterMm)) + " mm"));
  if (std::abs(req.radius_mm) <= req.aperture_mm / 2)
    return refuse(Fault::kReferenceInvalid, invalid("radius_mm", "|radius| must exceed half the aperture (a sphere of that aperture)"));
  if (!std::isfinite(req.nominal_z_mm) || std::abs(req.nominal_z_mm) > 100)
    return refuse(Fault::kReferenceInvalid, invalid("nominal_z_mm", "must be within 100 mm of the support plane"));
  if (!std::isfinite(req.grid_mm) || req.grid_mm < 0)
    return refuse(Fault::kReferenceInvalid, invalid("grid_mm", "must be >= 0 (0: the recipe's)"));
  if (!std::isfinite(req.edge_exclusion_mm) || req.edge_exclusion_mm < 0 || req.edge_exclusion_mm > req.aperture_mm / 4)
    return refuse(Fault::kReferenceInvalid, invalid("edge_exclusion_mm", "must be 0 .. a quarter of the aperture (0: the recipe's)"));
  auto job = std::make_unique<Job>();
  job->request.wafer_id = kReferenceSphereWaferId;
  job->sphere = SimSphere{req.radius_mm, req.aperture_mm, req.nominal_z_mm};
  job->tolerance = req.tolerance;
  job->kind = MeasurementKind::kSingle;
  auto loaded = load_recipe(*store_, req.recipe.empty() ? default_sim_recipe(300).name : req.recipe, std::nullopt);
  if (auto* e = std::get_if<FaultError>(&loaded)) {
    out.error = std::move(*e);
    return out;
  }
  // The recipe's fringes and camera settings, the sphere's geometry; no
  // wafer limits (the verdict is the judgement) and no stress.
  job->recipe = std::move(std::get<LoadedRecipe>(loaded).recipe);
  job->recipe_version = std::get<LoadedRecipe>(loaded).version;
  Recipe& r = job->recipe;
  r.wafer_diameter_mm = req.aperture_mm;
  if (req.grid_mm > 0) r.grid_mm = req.grid_mm;
  if (req.edge_exclusion_mm > 0) r.edge_exclusion_mm = req.edge_exclusion_mm;
  r.edge_exclusion_mm = std::min(r.edge_exclusion_mm, r.wafer_diameter_mm / 4);
  r.kind = MeasurementKind::kSingle;
  r.stress_mpa = r.bow_um = r.warp_um = Limit{};
  if (Status s = validate(r, "reference"); !s) return refuse(Fault::kReferenceInvalid, s.error());
  if (req.calibration_id.empty()) return enqueue_capture(std::move(job), true);
  // Another stored calibration than the active one: its geometry, checked
  // as an activation would check it.
  auto geometry = calibrations_->stored_geometry(req.calibration_id);
  if (auto* e = std::get_if<FaultError>(&geometry)) {
    out.error = std::move(*e);
    return out;
  }
  job->use(std::get<MeasurementGeometry>(geometry));
  return enqueue_capture(std::move(job), false);
}

StartOutcome Controller::reprocess(const ReprocessRequest& req) {
  StartOutcome out;
  auto refuse = [&](Fault f, Error e) {
    out.error = fault(f, std::move(e));
    return out;
  };
  const std::string what = "measurement " + std::to_string(req.id);
  auto src = store_->get(req.id);
  if (!src.ok()) return refuse(src.error().code == ErrorCode::kNotFound ? Fault::kMeasurementNotFound : Fault::kStoreCorrupt, src.error());
  if (src->state != "done") return refuse(Fault::kNoRawFrames, invalid("id", what + " is " + src->state + ": only a done measurement can be reprocessed"));
  auto job = std::make_unique<Job>();
  job->frames_dir = store_->result_dir(req.id);
  std::error_code ec;
  if (!fs::exists(job->frames_dir / "dataset.json", ec))
    return refuse(Fault::kNoRawFrames, invalid("id", what + " kept no raw frames (its recipe's keep_raw_frames was false)"));
  auto ds = read_dataset(job->frames_dir);
  if (!ds.ok()) return refuse(Fault::kStoreCorrupt, ds.error());
  auto loaded = load_recipe(*store_, req.recipe.empty() ? src->recipe_name : req.recipe, req.recipe_version);
  if (auto* e = std::get_if<FaultError>(&loaded)) {
    out.error = std::move(*e);
    return out;
  }
  auto kind = parse_kind(src->kind, "kind");
  if (!kind.ok()) return refuse(Fault::kStoreCorrupt, kind.error());
  job->recipe = std::move(std::get<LoadedRecipe>(loaded).recipe);
  job->recipe_version = std::get<LoadedRecipe>(loaded).version;
  job->kind = *kind;
  job->request.wafer_id = src->wafer_id;
  job->request.lot = src->lot;
  job->request.slot = src->slot;
  job->pre_id = src->pre_id;
  job->camera = ds->camera;
  job->screen = ds->screen;
  job->calibration_id = src->calibration_id;
  job->reprocessed_from = req.id;
  job->frames_dataset = std::move(*ds);
  if (job->pre_id) {
    auto pre = store_->get(*job->pre_id);
    if (!pre.ok() || pre->state != "done")
      return refuse(Fault::kNoPreMeasurement, invalid("id", what + " is a post of pre " + std::to_string(*job->pre_id) + ", which is " +
                                                                (pre.ok() ? pre->state : std::string("missing")) + ": its stress cannot be computed again"));
  }
  {
    std::lock_guard lock(mu_);
    // It takes the worker's one queue place, so it is refused while a wafer
    // is being captured (that wafer would wait for it) or queued.
    if (auto why = refusal_locked(!process_queue_.empty())) {
      out.error = std::move(why);
      return out;
    }
    MeasurementRecord rec;
    rec.wafer_id = src->wafer_id;
    rec.lot = src->lot;
    rec.slot = src->slot;
    rec.kind = src->kind;
    rec.recipe_name = job->recipe.name;
    rec.recipe_version = job->recipe_version;
    rec.calibration_id = src->calibration_id;
    rec.started_unix_ms = unix_ms();
    rec.pre_id = src->pre_id;
    rec.reprocessed_from = req.id;
    auto id = store_->begin_measurement(rec);
    if (!id.ok()) {
      out.error = fault(Fault::kStoreWriteFailed, id.error());
      return out;
    }
    job->id = *id;
    out.id = *id;
    cancel_ = false;
    status_.state = State::kProcessing;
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
      status_.state = State::kProcessing;
    }
    cv_.notify_all();
    bus_.publish(state_event(State::kProcessing));
  }
}

void Controller::run_capture(Job& job) {
  set_state(State::kLoading, job.id);
  publish_progress(job.id, 0, "loading");
  auto world = hal::sim::world_of(devices_);
  if (world && job.sphere) {
    auto scene = sim_sphere_scene(*job.sphere, world->scene());
    if (!scene.ok()) return fail_capture(job, fault(Fault::kInternal, scene.error()));
    if (Status s = world->place_wafer(*scene); !s.ok()) return fail_capture(job, fault(Fault::kInternal, s.error()));
  } else if (world && job.sim_wafer) {
    auto scene = sim_wafer_scene(*job.sim_wafer, job.kind, world->scene(), static_cast<std::uint64_t>(job.id));
    if (!scene.ok()) return fail_capture(job, fault(Fault::kInternal, scene.error()));
    if (Status s = world->place_wafer(*scene); !s.ok()) return fail_capture(job, fault(Fault::kInternal, s.error()));
  }
  // The recipe's exposure and gain over the config's camera settings.
  int camera_buffers = hal::CameraSettings{}.buffers;
  if (devices_.camera) {
    const nlohmann::json* cam = jf::optional_member(config_.hardware, "camera");
    auto settings = hal::parse_camera_settings(cam != nullptr ? *cam : nlohmann::json::object(), "hardware.camera");
    if (!settings.ok()) return fail_capture(job, fault(Fault::kHardwareUnavailable, settings.error()));
    settings->exposure_us = job.recipe.exposure_us;
    if (job.recipe.gain_db) settings->gain_db = job.recipe.gain_db;
    if (Status s = devices_.camera->configure(*settings); !s.ok()) return fail_capture(job, fault(Fault::kHardwareUnavailable, s.error()));
    camera_buffers = settings->buffers;
  }
  set_state(State::kCapturing, job.id);
  CapturePlan plan;
  const hal::DisplayMode mode = devices_.display ? devices_.display->mode() : hal::DisplayMode{};
  FringeSequence seq = default_sequence(mode.width, mode.height);
  if (!job.recipe.periods_u_px.empty()) {
    seq.periods_u_px = job.recipe.periods_u_px;
    seq.periods_v_px = job.recipe.periods_v_px;
  }
  seq.steps = job.recipe.steps;
  plan.frames = seq.frames();
  plan.settle = std::chrono::milliseconds(static_cast<int>(job.recipe.settle_ms));
  plan.retries = config_.frame_retries;
  plan.frame_timeout = config_.frame_timeout;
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
                                            process_options(job.recipe).decode, config_.processing_priority, camera_buffers,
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

// A study's last member: the study over the earlier members' stored
// results and this one's (in `dir`, being written), into dir/study and
// the "study" block of this summary.json.
Status Controller::write_study(const Job& job, const MeasurementRecord& fin, const fs::path& dir) {
  auto metrics_of = [](const MeasurementRecord& r) {
    return std::map<std::string, std::optional<double>>{
        {"stress_mean_mpa", r.stress_mean_mpa}, {"stress_x_center_mpa", r.stress_x_center_mpa}, {"stress_y_center_mpa", r.stress_y_center_mpa},
        {"bow_um", r.bow_um},                   {"warp_um", r.warp_um},                         {"radius_m", r.radius_m}};
  };
  std::vector<StudyMember> members;
  for (std::int64_t id : job.study_of) {
    PMD_TRY_ASSIGN(MeasurementRecord rec, store_->get(id));
    members.push_back({id, store_->result_dir(id), metrics_of(rec)});
  }
  members.push_back({job.id, dir, metrics_of(fin)});
  PMD_TRY_ASSIGN(const Study study, repeat_study(members));
  fs::create_directories(dir / "study");
  PMD_TRY(write_study_files(dir / "study", study, {{"wafer_id", job.request.wafer_id}, {"recipe", job.recipe.name}}));
  PMD_TRY_ASSIGN(nlohmann::json summary, jf::read_json_file(dir / "summary.json"));
  summary["study"] = study_json(study);
  return write_text_atomic(dir / "summary.json", summary.dump(2) + "\n");
}

// Decode (the capture's own decode, or a stored dataset's frames), then
// reconstruct; the decoded screen coordinates (46 MB at 1920 x 1200) live
// only inside.
std::variant<MeasurementResult, FaultError> Controller::compute_maps(Job& job, const ProcessOptions& o) {
  std::optional<DecodeResult> decoded;
  if (job.frames_dataset) {
    publish_progress(job.id, 5, "load and decode frames");
    // A frame file's problem is the store's (503), one of the frames
    // themselves the decode's. Each frame is a checkpoint: its progress,
    // and an abort stops the decode there.
    DatasetDecodeStep failed = DatasetDecodeStep::kFrames;
    auto d = require_decoded_pixels(decode_dataset_frames(
        job.frames_dir, *job.frames_dataset, o.decode, failed, [&](std::size_t done, std::size_t total) {
          publish_progress(job.id, 5.0 + 75.0 * static_cast<double>(done) / static_cast<double>(total),
                           "load and decode frames " + std::to_string(done) + "/" + std::to_string(total));
          return !cancel_;
        }));
    if (!d.ok() && d.error().code == ErrorCode::kCancelled) {
      std::lock_guard lock(mu_);
      return fault(stopping_ ? Fault::kAbortedByShutdown : Fault::kAbortedByOperator, d.error());
    }
    if (!d.ok()) return fault(failed == DatasetDecodeStep::kFrameFile ? Fault::kStoreCorrupt : Fault::kDecodeFailed, d.error());
    decoded = std::move(*d);
    publish_progress(job.id, 80, "reconstruct");
  } else {
    // Decoded while the capture ran (and the kept frames written).
    auto d = require_decoded_pixels(job.decode->finish());
    const Status kept = job.decode->kept();
    job.decode.reset();
    if (!kept.ok())
      return fault(kept.error().code == ErrorCode::kNoSpace ? Fault::kDiskFull : Fault::kStoreWriteFailed, kept.error());
    if (!d.ok()) return fault(Fault::kDecodeFailed, d.error());
    decoded = std::move(*d);
  }
  auto m = process_decoded(*decoded, job.camera, job.screen, o, job.cache);
  if (!m.ok() && m.error().code == ErrorCode::kCancelled) {
    std::lock_guard lock(mu_);
    return fault(stopping_ ? Fault::kAbortedByShutdown : Fault::kAbortedByOperator, m.error());
  }
  if (!m.ok()) return fault(Fault::kReconstructionFailed, m.error());
  return std::move(*m);
}

// summary.json's blocks beside the maps: the measurement's identity, the
// processing options, its recipe, the quality verdict, the capture's
// retries and time.
nlohmann::json Controller::summary_extra(const Job& job, const ProcessOptions& o, const QualityReport& quality) const {
  const Recipe& r = job.recipe;
  return nlohmann::json{
      {"measurement",
       {{"id", job.id}, {"wafer_id", job.request.wafer_id}, {"lot", job.request.lot}, {"slot", job.request.slot},
        {"kind", to_string(job.kind)}, {"recipe", r.name}, {"recipe_version", job.recipe_version}, {"calibration", job.calibration_id},
        {"pre_id", job.pre_id ? nlohmann::json(*job.pre_id) : nlohmann::json(nullptr)},
        {"reprocessed_from", job.reprocessed_from ? nlohmann::json(*job.reprocessed_from) : nlohmann::json(nullptr)}}},
      {"options", processing_options_json(o, job.screen.sag.has_value())},
      {"recipe", recipe_to_json(r)},
      {"quality", quality_report_to_json(quality)},
      {"capture",
       {{"retries", job.capture.retries_used},
        {"resyncs", job.capture.resyncs},
        {"seconds", std::chrono::duration<double>(job.capture.capture_time).count()}}}};
}

// The reference sphere's verdict and what verification.json records of it.
std::optional<FaultError> Controller::verify_sphere(const Job& job, const ProcessOptions& o, const MeasurementResult& m,
                                                    ResultToStore& out) const {
  auto v = verify_reference_sphere(apply_edge_exclusion(m.height, o.diameter_mm, o.edge_exclusion_mm), job.sphere->radius_mm,
                                   job.tolerance);
  if (!v.ok()) return fault(Fault::kReconstructionFailed, v.error());
  out.verdict = std::move(*v);
  VerificationInputs& vin = out.verification;
  vin.calibration_file = job.calibration_file;
  vin.calibration_sha256 = job.calibration_id;
  vin.screen_sag_compensation = job.screen.sag.has_value();
  vin.radius_mm = job.sphere->radius_mm;
  vin.diameter_mm = o.diameter_mm;
  vin.edge_exclusion_mm = o.edge_exclusion_mm;
  vin.tolerance = job.tolerance;
  vin.date = iso8601_utc(std::chrono::system_clock::now());
  return std::nullopt;
}

// The result directory's files (finish_measurement writes them into a
// temporary that becomes the result whole): the maps or the verification,
// the kept raw frames as a dataset, a post's stress and dies, a study.
Status Controller::write_result(const Job& job, const ProcessOptions& o, const MeasurementResult& m, const ResultToStore& out,
                                const MeasurementRecord& fin, const fs::path& dir) {
  if (out.verdict)
    PMD_TRY(write_verification_result(dir, m, out.extra, out.verification, *out.verdict));
  else
    PMD_TRY(write_measurement_files(dir, m, out.extra));
  if (job.recipe.keep_raw_frames) {
    fs::create_directories(dir / "frames");
    std::vector<std::string> files;
    for (std::size_t k = 0; k < job.capture.shown.size(); ++k) {
      files.push_back("frames/" + kept_frame_name(k));
      PMD_TRY(link_or_copy(job.frames_dataset ? job.frames_dir / job.frames_dataset->frames[k].file
                                              : job.spool.dir / kept_frame_name(k),
                           dir / files.back()));
    }
    PMD_TRY(write_text_atomic(dir / "dataset.json", dataset_to_json(raw_frames_dataset(job.camera, job.screen, o, job.capture, files)).dump(2) + "\n"));
  }
  if (out.stress) {
    const StressStep& st = out.stress->step;
    const Judgement& j = out.judgement;
    fs::create_directories(dir / "stress");
    if (!j.dies.empty()) PMD_TRY(write_text_atomic(dir / "stress" / "dies.csv", die_table_csv(j.dies, j.verdicts)));
    std::vector<NamedMap> more = stress_step_maps(st);
    if (!j.dies.empty()) more.push_back({"die_stress", "MPa", die_stress_map(st.grid, j.dies)});
    PMD_TRY(write_stress_files(dir / "stress", st.grid, st.stress, st.height_change_mm, st.mean_curvature_change, st.summary,
                               out.stress->extra, more));
  }
  if (!job.study_of.empty()) PMD_TRY(write_study(job, fin, dir));
  return Status::Ok();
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
    if (idle) status_.state = State::kDone;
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
  if (cancel_) return fail(job, fault(Fault::kAbortedByOperator, Error{ErrorCode::kInvalidArgument, "processing", "aborted before processing"}));
  publish_progress(job.id, 80, "decode and reconstruct");
  const Recipe& r = job.recipe;
  ProcessOptions o = process_options(r);
  o.screen_pose_sigma = job.screen_sigma;
  // A reference sphere's apex is where the integration is anchored: its
  // height over the support plane is known, as a wafer's support is.
  if (job.sphere) o.seed_z_mm = job.sphere->apex_z_mm;
  if (Status s = validate(o); !s.ok()) return fail(job, fault(Fault::kRecipeInvalid, s.error()));
  // Each RC round is a checkpoint: its progress, and an abort stops the
  // reconstruction there rather than after the last round.
  o.on_round = [this, id = job.id, n = o.iterations](const RcRound& round) {
    publish_progress(id, 80.0 + 15.0 * round.round / n, "reconstruct, round " + std::to_string(round.round) + "/" + std::to_string(n));
    return !cancel_;
  };
  if (job.frames_dataset) {
    // What the new result's dataset.json says of its (linked) frames.
    job.capture.bit_depth = job.frames_dataset->bit_depth;
    job.capture.shown.clear();
    for (const DatasetFrame& f : job.frames_dataset->frames) job.capture.shown.push_back(f.shown);
  }
  auto computed = compute_maps(job, o);
  if (std::holds_alternative<FaultError>(computed)) return fail(job, std::get<FaultError>(computed));
  auto m = &std::get<MeasurementResult>(computed);
  // The gates before anything is stored: a result outside them is not a
  // result (docs/recipes.md "Quality gates").
  const QualityReport quality = judge_quality(m->quality, r.quality);
  if (!quality.passed())
    return fail(job, fault(Fault::kQualityGate, Error{ErrorCode::kInvalidArgument, "measurement " + std::to_string(job.id) + " quality",
                                                      quality.failures()}));
  publish_warnings(job.id, m->warnings);
  publish_progress(job.id, 95, "store");
  MeasurementRecord fin;
  // The same numbers as summary.json's metrics (NaN and a flat wafer's
  // infinite radius are absent).
  fin.bow_um = finite_or_none(m->shape.bow_um);
  fin.warp_um = finite_or_none(m->shape.warp_um);
  fin.radius_m = finite_or_none(m->shape.radius_m);
  ResultToStore out;
  out.extra = summary_extra(job, o, quality);
  // A post's stress, before anything is written.
  if (job.kind == MeasurementKind::kPost && job.pre_id) {
    auto st = post_stress(store_->result_dir(*job.pre_id), *job.pre_id, job.id, r, o, *m);
    if (std::holds_alternative<FaultError>(st)) return fail(job, std::get<FaultError>(std::move(st)));
    out.stress = std::get<PostStress>(std::move(st));
    publish_warnings(job.id, out.stress->step.warnings);
    fin.stress_mean_mpa = out.stress->mean_mpa;
    fin.stress_x_center_mpa = out.stress->x_center_mpa;
    fin.stress_y_center_mpa = out.stress->y_center_mpa;
  }
  auto judged = judge_measurement(r, fin, out.stress ? &*out.stress : nullptr);
  if (std::holds_alternative<FaultError>(judged)) return fail(job, std::get<FaultError>(std::move(judged)));
  out.judgement = std::get<Judgement>(std::move(judged));
  if (!out.judgement.dies_json.is_null()) out.extra["dies"] = out.judgement.dies_json;
  // The stress maps' uncertainty beside the measurement's own, so that
  // GetSummary (which returns this summary) has it.
  if (out.stress && !out.stress->step.stress.u.empty()) out.extra["stress_uncertainty"] = stress_uncertainty_json(out.stress->step.stress);
  fin.judgement = out.judgement.judgement;
  // A verification: the sphere judged over the recipe's edge exclusion;
  // the verdict is the judgement.
  if (job.sphere) {
    if (auto e = verify_sphere(job, o, *m, out)) return fail(job, std::move(*e));
    fin.judgement = out.verdict->passed() ? "pass" : "fail";
  }
  fin.finished_unix_ms = unix_ms();
  const auto stored = store_->finish_measurement(
      job.id, [&](const fs::path& dir) { return write_result(job, o, *m, out, fin, dir); }, fin);
  job.spool.remove();  // linked into the result, or of no use after a failed write
  if (!stored.ok()) {
    return fail(job, fault(stored.error().code == ErrorCode::kNoSpace ? Fault::kDiskFull : Fault::kStoreWriteFailed, stored.error()));
  }
  publish_result(job);
}

}  // namespace pmd::controller
