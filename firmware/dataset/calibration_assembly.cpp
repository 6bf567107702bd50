#include "dataset/calibration_assembly.hpp"

#include <algorithm>
#include <cmath>

namespace pmd {

namespace {

ResidualRecord record(const PoseResiduals& r) { return {r.count, r.rms_mm, r.rms_px, r.median_mm, r.p95_mm, r.max_mm}; }

// All poses as one: RMS over every correspondence; the order statistics
// are the worst pose's (an upper bound, not a pooled quantile).
ResidualRecord pooled(const std::vector<PoseResiduals>& v) {
  ResidualRecord out;
  double ss = 0, ssp = 0;
  for (const PoseResiduals& r : v) {
    out.count += r.count;
    ss += r.rms_mm * r.rms_mm * static_cast<double>(r.count);
    ssp += r.rms_px * r.rms_px * static_cast<double>(r.count);
    out.max_mm = std::max(out.max_mm, r.max_mm);
    out.p95_mm = std::max(out.p95_mm, r.p95_mm);
    out.median_mm = std::max(out.median_mm, r.median_mm);
  }
  if (out.count) {
    out.rms_mm = std::sqrt(ss / static_cast<double>(out.count));
    out.rms_px = std::sqrt(ssp / static_cast<double>(out.count));
  }
  return out;
}

nlohmann::json sag_json(const ScreenCalibrationOptions& so, const ScreenCalibration& cal) {
  if (!so.fit_sag) return nullptr;
  nlohmann::json models = nlohmann::json::array();
  for (const auto& m : cal.sag_models) models.push_back({{"degree", m.degree}, {"terms", m.terms}, {"bic", m.bic}});
  return {{"method", to_string(so.sag_method)},
          {"max_degree", so.sag.degree},
          {"degree", cal.sag_degree},
          {"models", models},
          {"node_spacing_px", so.sag.node_spacing_px},
          {"check_pv_mm", cal.sag_check_pv_mm},
          {"rms_std_mm", cal.bundle.uncertainty.sag_rms_std_mm},
          {"max_std_mm", cal.bundle.uncertainty.sag_max_std_mm}};
}

nlohmann::json joint_json(const JointCalibration& j) {
  return {{"board_sigma_px", j.board_sigma_px},
          {"screen_sigma_mm", j.screen_sigma_mm},
          {"sigma0", j.uncertainty.sigma0},
          {"board_rms_px", j.board_rms_px},
          {"board_views", j.board_poses.size()},
          {"iterations", j.summary.iterations},
          {"sag_rounds", j.sag_rounds},
          {"converged", j.summary.converged},
          {"residuals", j.summary.residuals},
          {"time_s", j.summary.time_s}};
}

}  // namespace

Expected<CameraCalibration> camera_calibration_from_file(const CameraFile& camera, const std::string& file) {
  if (camera.views.empty())
    return Error{ErrorCode::kInvalidArgument, file + ": views",
                 "has no board views (a camera.json written by hand or by an older pmd-lab): run calibrate camera "
                 "again to refine jointly"};
  if (!(camera.rms_px > 0))
    return Error{ErrorCode::kInvalidArgument, file + ": rms_px", "must be > 0: it is the board corners' noise level"};
  CameraCalibration out;
  out.camera = camera.camera;
  out.rms_px = camera.rms_px;
  for (const BoardViewRecord& v : camera.views) {
    out.corners.push_back({v.image, v.board_mm, v.pixel});
    out.board_poses.push_back({v.R, v.t_mm});
  }
  return out;
}

CameraFile camera_file_of(const CameraCalibration& cal, const BoardRecord& board, const CameraCalibrationOptions& o) {
  CameraFile cf;
  cf.board = board;
  cf.camera = cal.camera;
  cf.rms_px = cal.rms_px;
  cf.std = {cal.std.fx, cal.std.fy, cal.std.cx, cal.std.cy, cal.std.dist};
  cf.fit = CameraFitRecord{o.square_pixels, o.fix_k3, o.fix_tangential};
  for (const BoardView& v : cal.views) cf.images.push_back({v.name, v.detected, v.rms_px});
  for (std::size_t k = 0; k < cal.corners.size(); ++k)  // for calibrate screen --joint
    cf.views.push_back({cal.corners[k].name, cal.corners[k].board_mm, cal.corners[k].pixel, cal.board_poses[k].R, cal.board_poses[k].t});
  cf.warnings = cal.warnings;
  return cf;
}

Expected<CalibrationFile> assemble_calibration(const CalibrationRun& run, const ScreenCalibration& cal,
                                               const std::optional<StageCalibration>& stage) {
  if (run.pose_paths.size() != cal.mirrors.size() || cal.bundle.residuals.size() != cal.mirrors.size())
    return invalid("pose_paths", std::to_string(run.pose_paths.size()) + " pose datasets for " +
                                     std::to_string(cal.mirrors.size()) + " calibrated mirrors");
  CalibrationFile cf;
  cf.camera = cal.camera;
  if (stage) {
    cf.camera.R_wc = stage->R_wc;
    cf.camera.t_wc = stage->t_wc;
    cf.has_stage = true;
    StageRecord s;
    s.dataset = run.stage_path;
    s.flat_thickness_mm = run.flat_thickness_mm;
    s.orientation = stage->orientation;
    s.flat_normal_std_deg = stage->flat_normal_std_deg;
    s.flat_distance_std_mm = stage->flat_distance_std_mm;
    s.centre_std_mm = stage->centre_std_mm;
    s.orientation_std_deg = stage->orientation_std_deg;
    s.edge_diameter_mm = stage->edge_diameter_mm;
    s.edge_rms_mm = stage->edge_rms_mm;
    s.residuals = record(stage->flat_residuals);
    cf.stage = s;
  } else {
    // Without a stage frame the world is the camera frame.
    cf.camera.R_wc.setIdentity();
    cf.camera.t_wc.setZero();
  }
  cf.screen = cal.screen;
  const BundleUncertainty& u = cal.bundle.uncertainty;
  for (std::size_t k = 0; k < cal.mirrors.size(); ++k)
    cf.mirrors.push_back({run.pose_paths[k], cal.mirrors[k].normal_c, cal.mirrors[k].distance_mm,
                          u.mirror_normal_deg[k], u.mirror_distance_mm[k], record(cal.bundle.residuals[k])});
  cf.camera_rms_px = run.camera.rms_px;
  cf.camera_std = run.camera.std;
  if (run.joint) {
    const std::array<double, 9>& s = run.joint->uncertainty.intrinsics;  // fx fy cx cy k1 k2 p1 p2 k3
    cf.camera_rms_px = run.joint->board_rms_px;
    cf.camera_std = {s[0], s[1], s[2], s[3], {s[4], s[5], s[6], s[7], s[8]}};
  }
  cf.screen_rotation_std_deg = u.screen_rotation_deg;
  cf.screen_translation_std_mm = u.screen_translation_mm;
  cf.sigma0_mm = u.sigma0;
  cf.residuals = pooled(cal.bundle.residuals);
  cf.residuals_without_sag = pooled(cal.residuals_flat);
  if (cal.screen.sag && !cal.screen.sag->z_mm.empty()) {
    const auto [lo, hi] = std::minmax_element(cal.screen.sag->z_mm.begin(), cal.screen.sag->z_mm.end());
    cf.sag_pv_mm = *hi - *lo;
  }
  std::string camhash = run.camera_sha256;
  if (camhash.empty()) {
    PMD_TRY_ASSIGN(camhash, sha256_file(run.camera_path));
  }
  cf.sources.push_back({"camera", run.camera_path, camhash});
  for (const std::string& p : run.pose_paths) {
    PMD_TRY_ASSIGN(std::string h, sha256_dataset(p));
    cf.sources.push_back({"pose", p, h});
  }
  if (!run.stage_path.empty()) {
    PMD_TRY_ASSIGN(std::string h, sha256_dataset(run.stage_path));
    cf.sources.push_back({"stage", run.stage_path, h});
  }
  if (!run.fiducials_path.empty()) {
    PMD_TRY_ASSIGN(std::string h, sha256_file(run.fiducials_path));
    cf.sources.push_back({"fiducials", run.fiducials_path, h});
  }
  cf.created = iso8601_utc(run.created);
  cf.software = run.software;
  const ScreenCalibrationOptions& so = run.options;
  cf.method = {{"cost", to_string(so.bundle.cost)},
               {"robust_loss", to_string(so.bundle.loss)},
               {"loss_scale_mm", so.bundle.loss_scale_mm},
               {"stride_px", run.stride_px},
               {"sag", sag_json(so, cal)},
               {"initial", so.initial_screen ? "given" : "closed form (Takahashi, Nobuhara, Matsuyama 2012)"},
               {"rounds", cal.rounds.size()},
               {"joint", run.joint ? joint_json(*run.joint) : nlohmann::json(nullptr)},
               {"time_s", cal.time_s}};
  cf.warnings = cal.warnings;
  if (stage)
    for (const std::string& w : stage->warnings) cf.warnings.push_back(w);
  if (so.bundle.cost == BundleCost::kReprojection2D)
    cf.warnings.push_back("2D reprojection adjustment: the camera intrinsics were changed by the fit (comparison only)");
  return cf;
}

}  // namespace pmd
