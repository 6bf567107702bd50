#include "pipeline/screen_fit.hpp"

#include <filesystem>
#include <optional>

#include "dataset/calibration_assembly.hpp"

namespace pmd {

namespace fs = std::filesystem;

Expected<DecodedPose> decode_pose_dataset(const std::string& dir, double min_modulation) {
  DecodedPose out;
  PMD_TRY_ASSIGN(out.dataset, read_dataset(dir, DatasetKind::kCalibration));
  DecodeOptions o;
  o.min_modulation_fs = min_modulation;
  // The calibration reads the eroded mask itself (its own edge margin, the
  // stage's rim): no fitted coordinates enter it.
  o.extend_px = 0;
  PMD_TRY_ASSIGN(out.decoded, decode_dataset_frames(dir, out.dataset, o));
  return out;
}

Status same_pose_settings(const Dataset& ref, const std::string& ref_name, const Dataset& ds, const std::string& name,
                          const CameraModel& cal) {
  const std::string f = (fs::path(name) / "dataset.json").string();
  if (ds.camera.width != cal.width || ds.camera.height != cal.height)
    return invalid(f + ": camera.width", std::to_string(ds.camera.width) + "x" + std::to_string(ds.camera.height) +
                                             " images, but the camera calibration is for " + std::to_string(cal.width) +
                                             "x" + std::to_string(cal.height) + ": datasets from different camera settings");
  if (ds.bit_depth != ref.bit_depth)
    return invalid(f + ": camera.bit_depth", "differs from " + ref_name + ": datasets from different camera settings");
  if ((ds.camera.K - ref.camera.K).norm() > 1e-9 || ds.camera.dist != ref.camera.dist)
    return invalid(f + ": camera.K", "differs from " + ref_name +
                                         "'s (refocused or another lens?): datasets from different camera settings");
  if (ds.screen.width_px != ref.screen.width_px || ds.screen.height_px != ref.screen.height_px ||
      ds.screen.pitch_u_mm != ref.screen.pitch_u_mm || ds.screen.pitch_v_mm != ref.screen.pitch_v_mm)
    return invalid(f + ": screen", "panel size or pitch differs from " + ref_name);
  return Status::Ok();
}

Expected<ObservedPoses> observe_poses(const std::vector<std::string>& poses, const CameraModel& camera, int stride_px,
                                      double min_modulation, const std::function<void(const ScreenFitPose&)>& on_pose) {
  ObservedPoses out;
  ObservationOptions oo;
  oo.stride_px = stride_px;
  for (const std::string& p : poses) {
    PMD_TRY_ASSIGN(DecodedPose dp, decode_pose_dataset(p, min_modulation));
    if (out.observations.empty()) out.reference = dp.dataset;
    PMD_TRY(same_pose_settings(out.reference, poses.front(), dp.dataset, p, camera));
    PMD_TRY_ASSIGN(PoseObservations obs,
                   observations_from_decode(dp.decoded, p, dp.dataset.screen.width_px, dp.dataset.screen.height_px, oo));
    ScreenFitPose r{p, dp.decoded.stats.pixels, dp.decoded.stats.valid, obs.size(), dp.decoded.warnings};
    if (on_pose) on_pose(r);
    out.reports.push_back(std::move(r));
    out.observations.push_back(std::move(obs));
  }
  return out;
}

Expected<ScreenFit> fit_screen(const ScreenFitInput& in, const std::function<void(const ScreenFitPose&)>& on_pose) {
  if (in.poses.size() < 3)
    return invalid("poses", std::to_string(in.poses.size()) + " mirror poses; at least 3, tilted about two axes (docs/calibration.md step 2)");
  const ScreenFitOptions& o = in.options;
  ScreenFit out;
  PMD_TRY_ASSIGN(ObservedPoses observed, observe_poses(in.poses, in.camera.camera, o.stride_px, o.min_modulation, on_pose));
  out.poses = std::move(observed.reports);
  const std::vector<PoseObservations>& poses = observed.observations;
  ScreenModel panel = observed.reference.screen;
  panel.sag.reset();
  ScreenCalibrationOptions so;
  so.fit_sag = o.fit_sag;
  so.sag.degree = o.sag_degree;
  so.bundle.num_threads = o.threads;
  PMD_TRY_ASSIGN(out.calibration, calibrate_screen(in.camera.camera, panel, poses, so));
  CalibrationRun run;
  run.camera = in.camera;
  run.camera_path = in.camera_source;
  run.camera_sha256 = in.camera_sha256;
  run.pose_paths = in.poses;
  run.options = so;
  run.stride_px = o.stride_px;
  run.software = in.software;
  PMD_TRY_ASSIGN(out.file, assemble_calibration(run, out.calibration, std::nullopt));
  return out;
}

}  // namespace pmd
