// Controller::fit_calibration: the views checked against the store, the
// camera chosen, the fit run at the processing priority, the file stored.
#include "controller/calibration_fit.hpp"

#include <chrono>
#include <exception>

#include <nlohmann/json.hpp>

#include "base/version.hpp"
#include "dataset/calibration_assembly.hpp"
#include "dataset/images.hpp"
#include "controller/controller.hpp"
#include "hal/thread_priority.hpp"
#include "pipeline/result_io.hpp"

namespace pmd::controller {

namespace {

std::string view_field(std::size_t k) { return "view_ids[" + std::to_string(k) + "]"; }

FaultError views_invalid(const std::string& field, const std::string& reason) {
  return fault(Fault::kCalibrationViewsInvalid, invalid(field, reason));
}

// The camera of the fit: camera.json as sent, else the active
// calibration's intrinsics (its hash is the calibration's id, which is
// the SHA-256 of its file, or of "sim-truth" on the simulated tool).
std::variant<ScreenFitInput, FaultError> camera_input(const FitRequest& r, const MeasurementGeometry& active) {
  ScreenFitInput in;
  if (r.camera_json.empty()) {
    in.camera.camera = active.camera;
    in.camera_source = "calibration " + active.calibration_id;
    auto h = sha256_bytes(active.calibration_id);
    if (!h.ok()) return fault(Fault::kInternal, h.error());
    in.camera_sha256 = is_calibration_id(active.calibration_id) ? active.calibration_id : *h;
    return in;
  }
  nlohmann::json j = nlohmann::json::parse(r.camera_json, nullptr, false);
  if (j.is_discarded()) return fault(Fault::kCalibrationInvalid, invalid("camera_json", "is not JSON"));
  auto cam = camera_file_from_json(j, "camera_json");
  if (!cam.ok()) return fault(Fault::kCalibrationInvalid, cam.error());
  in.camera = std::move(*cam);
  in.camera_source = "camera.json (Calibration.Fit)";
  auto h = sha256_bytes(r.camera_json);
  if (!h.ok()) return fault(Fault::kInternal, h.error());
  in.camera_sha256 = *h;
  return in;
}

// A board view's first frame, as the camera recorded it.
Expected<BoardImage> board_image(const std::filesystem::path& dir, std::int64_t id) {
  PMD_TRY_ASSIGN(const Dataset ds, read_dataset(dir, DatasetKind::kCalibration));
  if (ds.frames.empty()) return invalid("frames", "the capture kept no frame");
  PMD_TRY_ASSIGN(Image<std::uint16_t> img, read_frame_png(dir / ds.frames.front().file));
  return BoardImage{"measurement " + std::to_string(id), std::move(img), ds.bit_depth};
}

BoardViewCheck check_board(const BoardImage& img, const CheckerboardSpec& board) {
  BoardViewCheck c;
  const auto corners = detect_checkerboard(img, board);
  if (!corners || corners->empty()) return c;
  c.corners = static_cast<int>(corners->size());
  Eigen::Vector2d lo = corners->front(), hi = corners->front();
  for (const auto& p : *corners) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  c.coverage = (hi - lo).prod() / (static_cast<double>(img.image.width) * img.image.height);
  return c;
}

// Step 1 from board views: each view's board, then (unless only checked)
// the intrinsics as pmd-lab calibrate camera fits them.
std::variant<FitOutcome, FaultError> fit_camera(const FitRequest& r, const std::vector<std::filesystem::path>& dirs, hal::BulkPriority priority) {
  if (Status st = validate(r.board); !st.ok()) {
    Error e = st.error();
    e.field = "board_" + e.field;  // the request's board_cols, board_rows, board_square_mm
    return fault(Fault::kCalibrationViewsInvalid, e);
  }
  FitOutcome out;
  std::vector<BoardImage> images;
  for (std::size_t k = 0; k < dirs.size(); ++k) {
    auto img = board_image(dirs[k], r.view_ids[k]);
    if (!img.ok()) return views_invalid(view_field(k), "measurement " + std::to_string(r.view_ids[k]) + ": " + img.error().message());
    images.push_back(std::move(*img));
  }
  CameraCalibrationOptions o;
  o.min_images = 3;
  Expected<CameraCalibration> cal = Error{ErrorCode::kInternal, "fit", "not run"};
  // The detection (about 0.1 s a view) and the fit at the processing
  // priority, as the screen's fit.
  try {
    cal = hal::run_as_bulk(priority, [&]() -> Expected<CameraCalibration> {
      for (const BoardImage& img : images) out.boards.push_back(check_board(img, r.board));
      if (r.check_only) return CameraCalibration{};
      return calibrate_camera(images, r.board, o);
    });
  } catch (const std::exception&) {
    cal = error_of_current_exception("fit");
  }
  if (r.check_only && cal.ok()) return out;
  if (!cal.ok()) return fault(is_out_of_memory(cal.error()) ? Fault::kOutOfMemory : Fault::kCalibrationFitFailed, cal.error());
  CameraFile cf = camera_file_of(*cal, BoardRecord{"checkerboard", r.board.cols, r.board.rows, 0, 0, r.board.square_mm, 0, ""}, o);
  for (std::size_t k = 0; k < dirs.size(); ++k) {
    auto h = sha256_dataset(dirs[k]);
    if (!h.ok()) return fault(Fault::kStoreCorrupt, h.error());
    cf.sources.push_back({"board_view", dirs[k].string(), *h});
  }
  cf.created = iso8601_utc(std::chrono::system_clock::now());
  out.camera_json = camera_file_to_json(cf).dump(2) + "\n";
  out.camera = std::move(*cal);
  return out;
}

}  // namespace

std::variant<FitOutcome, FaultError> Controller::fit_calibration(const FitRequest& r) {
  const std::size_t fewest = r.kind == FitKind::kCamera && r.check_only ? 1 : 3;
  if (r.view_ids.size() < fewest || r.view_ids.size() > kMaxFitViews)
    return views_invalid("view_ids", std::to_string(r.view_ids.size()) + " views; give " + std::to_string(fewest) + " .. " + std::to_string(kMaxFitViews) +
                                         (r.kind == FitKind::kCamera ? " board views" : " mirror poses, tilted about two axes"));
  if (r.stride_px < 1 || r.stride_px > 64) return fault(Fault::kCalibrationViewsInvalid, invalid("stride_px", "must be 1 .. 64"));
  // Each view: a done capture, once.
  std::vector<std::filesystem::path> dirs;
  for (std::size_t k = 0; k < r.view_ids.size(); ++k) {
    const std::int64_t id = r.view_ids[k];
    for (std::size_t i = 0; i < k; ++i)
      if (r.view_ids[i] == id) return views_invalid(view_field(k), "measurement " + std::to_string(id) + " is " + view_field(i) + " already");
    auto rec = store_->get(id);
    if (!rec.ok() && rec.error().code != ErrorCode::kNotFound) return fault(Fault::kStoreCorrupt, rec.error());
    if (!rec.ok()) return views_invalid(view_field(k), "no measurement " + std::to_string(id));
    if (rec->state != RecordState::kDone)
      return views_invalid(view_field(k), "measurement " + std::to_string(id) + " is " + to_string(rec->state) + ", not done");
    const std::filesystem::path dir = store_->result_dir(id);
    auto summary = read_summary(dir);
    if (!summary.ok() || !summary->value("capture_only", false))
      return views_invalid(view_field(k), "measurement " + std::to_string(id) + " is not a capture (its recipe '" + rec->recipe_name +
                                              "' is not capture_only)");
    dirs.push_back(dir);
  }
  if (r.kind == FitKind::kCamera) return fit_camera(r, dirs, config_.processing_priority);
  auto input = camera_input(r, calibrations_->active());
  if (auto* e = std::get_if<FaultError>(&input)) return std::move(*e);
  ScreenFitInput in = std::get<ScreenFitInput>(std::move(input));
  for (const auto& d : dirs) in.poses.push_back(d.string());
  in.options.stride_px = r.stride_px;
  in.options.fit_sag = r.fit_sag;
  in.software = "pmdd " + std::string(pmd::version());
  // At the processing priority, as a measurement's processing: a capture
  // that runs beside it keeps its pace.
  Expected<ScreenFit> fit = Error{ErrorCode::kInternal, "fit", "not run"};
  try {
    fit = hal::run_as_bulk(config_.processing_priority, [&] { return fit_screen(in); });
  } catch (const std::exception&) {
    fit = error_of_current_exception("fit");
  }
  if (!fit.ok()) {
    Error e = fit.error();
    if (is_out_of_memory(e)) return fault(Fault::kOutOfMemory, e);
    // A view's own problem (its decode, its settings, too few
    // correspondences) names the view, not the directory on the tool.
    for (std::size_t k = 0; k < in.poses.size(); ++k)
      if (e.field.rfind(in.poses[k], 0) == 0) {
        e.field = view_field(k) + e.field.substr(in.poses[k].size());
        e.reason = "measurement " + std::to_string(r.view_ids[k]) + ": " + e.reason;
        return fault(Fault::kCalibrationViewsInvalid, e);
      }
    if (e.field == "camera_json" || e.field.rfind("camera_json", 0) == 0) return fault(Fault::kCalibrationInvalid, e);
    return fault(Fault::kCalibrationFitFailed, e);
  }
  // No reference flat among the views: the stage frame (the camera's pose
  // over the support) is the active calibration's, which stays right while
  // the camera has not moved; the screen pose is in the camera frame and
  // does not depend on it.
  if (!fit->file.has_stage) {
    const MeasurementGeometry active = calibrations_->active();
    fit->file.camera.R_wc = active.camera.R_wc;
    fit->file.camera.t_wc = active.camera.t_wc;
    fit->file.has_stage = true;
    StageRecord kept;
    if (active.file) {
      if (auto f = read_calibration_file(*active.file); f.ok() && f->stage) kept = *f->stage;
    }
    kept.dataset = "kept from calibration " + active.calibration_id + (kept.dataset.empty() ? "" : " (" + kept.dataset + ")");
    if (kept.orientation.empty()) kept.orientation = "notch";
    fit->file.stage = kept;
    fit->file.warnings.push_back("the stage frame is kept from calibration " + active.calibration_id +
                                 ": no reference flat was captured; valid while the camera has not moved");
  }
  FitOutcome out;
  out.bytes = calibration_to_json(fit->file).dump(2) + "\n";
  out.stored = upload_calibration(out.bytes, r.label, false);
  if (!out.stored.ok()) return std::move(*out.stored.error);
  out.fit = std::move(*fit);
  return out;
}

}  // namespace pmd::controller
