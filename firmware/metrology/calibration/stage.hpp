// Step 5: the stage (world) frame of DESIGN.md measured, not assumed. A
// reference flat lies on the support pins: its reflecting face, fitted as
// a mirror plane with the calibrated screen held fixed, gives the support
// plane (offset by the flat's thickness) and z (up, toward the camera); the
// flat's circular edge, back-projected onto that plane, gives the wafer
// centre; its SEMI notch gives -y (x = y cross z). Fiducials with known
// stage coordinates, where the recipe gives them, fix centre and
// orientation instead (the edge centre is then a cross-check).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "metrology/calibration/bundle.hpp"
#include "metrology/calibration/mirror.hpp"
#include "metrology/calibration/observations.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

struct Fiducial {
  std::string name;
  Eigen::Vector2d world_xy_mm{0, 0};  // from the stage drawing / recipe
  double world_z_mm = 0;              // height above the support plane
  Eigen::Vector2d pixel{0, 0};        // where the camera sees it
};

struct StageObservation {
  std::string name;     // the dataset, for errors
  Image<float> u, v;    // decoded screen coordinates of the flat on the camera grid, NaN = none
  // Fringe modulation on the camera grid (DecodeResult::modulation). With
  // it the flat's edge is located to a fraction of a pixel where the
  // modulation falls to half its level, independent of the decoder's mask
  // erosion; without it, at the valid mask's edge shifted outward by
  // StageOptions::mask_edge_offset_px.
  Image<float> modulation;
  double thickness_mm = 0;   // reflecting face above the support plane
  double diameter_mm = 300;  // nominal diameter of the flat
  bool notch = true;         // a SEMI V-notch marks -y
  std::vector<Fiducial> fiducials;
};

// The flat's decode (u, v and modulation on the camera grid) as an
// observation; diameter, notch and fiducials keep their defaults.
StageObservation stage_observation(std::string name, const DecodeResult& decoded, double thickness_mm);

struct StageOptions {
  ObservationOptions observations;
  BundleOptions bundle;  // fix_screen is forced on
  // Edge pixels whose reflection lands this close to the panel's border are
  // the panel's edge, not the flat's.
  double panel_margin_px = 12.0;
  // The fitted edge circle must match the nominal diameter within this.
  double max_diameter_error_mm = 6.0;
  double notch_min_depth_mm = 0.3;
  // Without a modulation map: how far the true edge lies outside the
  // centre of the outermost valid pixel (the decoder's erode_px + 0.5).
  double mask_edge_offset_px = 3.5;
};

struct StageCalibration {
  Eigen::Matrix3d R_wc = Eigen::Matrix3d::Identity();  // X_c = R_wc X_w + t_wc
  Eigen::Vector3d t_wc = Eigen::Vector3d::Zero();
  MirrorPlane flat;               // the flat's reflecting face, camera frame
  PoseResiduals flat_residuals;   // of the plane fit, screen plane
  double flat_normal_std_deg = 0, flat_distance_std_mm = 0;
  double edge_diameter_mm = 0;    // of the fitted edge circle (pixel-centre edge, so slightly small)
  double edge_rms_mm = 0;         // edge points about the circle
  double centre_std_mm = 0;       // 1 sigma of the origin in the plane (edge circle, or fiducials)
  std::size_t edge_points = 0;
  std::string orientation;        // "notch" or "fiducials"
  double orientation_std_deg = 0; // 1 sigma of the in-plane rotation (notch or fiducials)
  double fiducial_rms_mm = 0;     // fiducials only
  double fiducial_vs_edge_mm = 0; // fiducials only: distance between the two centre estimates
  std::vector<std::string> warnings;
};

// Errors name the dataset: no decode, no edge, a diameter far from nominal,
// no notch found (and no fiducials), fiducials that do not fit.
Expected<StageCalibration> calibrate_stage(const CameraModel& camera, const ScreenModel& screen,
                                           const StageObservation& flat, const StageOptions& options = {});

}  // namespace pmd
