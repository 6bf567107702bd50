// The whole calibration in one adjustment: the board corners of step 1 and
// the mirror correspondences of steps 2-3 refined together (Ceres), the
// camera intrinsics, every board pose, the screen pose and every mirror
// plane free.
//
// Why: the inverse ray-trace adjustment (bundle.hpp) trusts the intrinsics,
// so their error passes one to one into the screen pose (docs/calibration.md:
// 0.078 mm from 25 simulated board views). The mirror data themselves say
// much about the camera rays (they fill the part of the image the wafer
// uses, with tens of thousands of points per pose), but alone they would
// trade the lens model against an unmodelled panel shape (Fig. 17). Here
// the board keeps the lens model physical and the mirror data sharpen it.
// Each residual is divided by its own noise level (board corners in camera
// px, mirror residuals in mm on the screen), so the sum is a likelihood
// and neither kind outweighs the other by its count of points alone.
//
// The mirror residual is that of bundle.hpp (the ray of a pixel reflected by
// its mirror meets the screen; distance to the phase-matched point). The
// ray now depends on the intrinsics through the inverse of the distortion:
// solved by Newton in double, its derivative by the implicit function
// theorem (one Newton step taken in Ceres' Jets from the converged point).
// The screen's sag, if the screen carries one, is held as given.
#pragma once

#include <array>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "metrology/calibration/bundle.hpp"
#include "metrology/calibration/camera_intrinsics.hpp"
#include "metrology/calibration/mirror.hpp"
#include "metrology/calibration/observations.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

struct JointOptions {
  // Noise level of one coordinate of a board corner, camera px, and of one
  // coordinate of a mirror residual, mm on the screen. 0: from the start's
  // own fits (refine_jointly's arguments), which is what a tool has.
  double board_sigma_px = 0;
  double screen_sigma_mm = 0;
  // Robust loss on the normalised residuals: Huber from this many sigma.
  double loss_scale_sigma = 10.0;
  bool fix_k3 = false;
  bool fix_tangential = false;
  // fx = fy throughout (a camera fit with square pixels); a start with
  // fx != fy begins from their mean.
  bool square_pixels = false;
  int max_iterations = 100;
  int num_threads = 1;
  // calibrate_screen_jointly with a sag: rounds of (sag fit, joint
  // refinement holding it) until the panel's points move less than this
  // between rounds, at most max_sag_rounds sag fits.
  int max_sag_rounds = 20;
  double sag_rounds_tolerance_mm = 0.002;
  double rank_tolerance = 1e-12;
};

struct JointUncertainty {
  double sigma0 = 0;  // a posteriori std of a normalised residual (1 when the noise levels are right)
  std::array<double, 9> intrinsics{};  // fx fy cx cy k1 k2 p1 p2 k3
  Eigen::Vector3d screen_rotation_deg{0, 0, 0};
  Eigen::Vector3d screen_translation_mm{0, 0, 0};
  std::vector<double> mirror_normal_deg;
  std::vector<double> mirror_distance_mm;
};

struct JointCalibration {
  CameraModel camera;  // refined intrinsics (R_wc, t_wc as given)
  ScreenModel screen;
  std::vector<MirrorPlane> mirrors;
  std::vector<BoardPose> board_poses;
  double board_sigma_px = 0, screen_sigma_mm = 0;  // the noise levels used
  double board_rms_px = 0;                         // over every corner (2D, as OpenCV's RMS)
  std::vector<PoseResiduals> residuals;            // per mirror pose, mm on the screen
  JointUncertainty uncertainty;
  BundleSummary summary;
  int sag_rounds = 0;  // calibrate_screen_jointly: sag fits made (0: none, the panel is flat or --no-sag)
};

// Starts from a camera calibration (its intrinsics, corners and board
// poses) and a screen calibration made with those intrinsics (its screen,
// mirrors and bundle sigma0 give the start and the mirror noise level).
// Errors: sizes that disagree (naming the field), an invalid start, a
// solver failure (kNumerical), a rank-deficient problem (kDegenerate,
// naming the parameters of the null direction).
Expected<JointCalibration> refine_jointly(const CameraCalibration& camera, const ScreenModel& screen,
                                          std::span<const MirrorPlane> mirrors, double screen_sigma0_mm,
                                          std::span<const PoseObservations> poses, const JointOptions& options = {});

// Makes a screen calibration carry the joint refinement's result, so that
// what follows it (the stage frame, the residual pictures, the file) uses
// the refined camera, screen and mirrors: their residuals (recomputed per
// observation with the refined model) and their 1-sigma. The first
// adjustment's record (residuals_flat, screen_flat) stays as it was.
void adopt_joint(ScreenCalibration& cal, const JointCalibration& joint, std::span<const PoseObservations> poses);

// Steps 2-3 with the intrinsics refined: the screen adjusted without a sag
// through the board intrinsics, then refine_jointly, then (with
// options.fit_sag) the sag fitted with the refined camera held, started
// from the joint poses; while a sag is selected, rounds of the joint
// refinement holding it and the sag fit holding the camera (JointOptions).
// Why this order: a sag fitted first soaks up the board intrinsics' error
// (0.35 mm PV on a flat panel in Cli.Joint*), and a joint refinement
// holding that sag makes the screen worse, not better; one round on a
// sagging panel leaves the intrinsics holding part of the sag.
// The result has adopted the joint refinement (adopt_joint); where the sag
// adjustment ran after it, each 1-sigma of the screen and mirrors is the
// larger of the two (the sag adjustment holds the intrinsics and so does
// not see their uncertainty). `joint_out` receives the refinement.
Expected<ScreenCalibration> calibrate_screen_jointly(const CameraCalibration& board, const ScreenModel& panel,
                                                     std::span<const PoseObservations> poses,
                                                     const ScreenCalibrationOptions& options,
                                                     const JointOptions& joint_options, JointCalibration* joint_out);

}  // namespace pmd
