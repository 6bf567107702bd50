// Step 3 of section 3: global refinement of the screen pose and every
// mirror pose by bundle adjustment (Ceres).
//
// kInverseRay (the default, the paper's method): camera intrinsics fixed;
// every valid pixel's pinhole ray (eq. 3) reflects off its pose's mirror
// (Householder, eq. 4) and meets the screen; the residual is the distance,
// in the screen plane, between that point and the phase-matched point
// (eq. 5), in mm. A robust loss keeps stray decodes from pulling.
//
// kReprojection2D (Appendix A, for comparison only, Fig. 17): the
// conventional 2D reprojection of the virtual screen points into the
// camera, intrinsics and distortion free. It absorbs unmodelled screen
// deformation into the lens model; never the default.
//
// The result carries its own uncertainty (mrcal's rule): the covariance
// sigma0^2 (J^T J)^-1 at the solution, and an explicit under-determined
// verdict when J^T J is rank deficient (one mirror pose, two poses, a
// degenerate set), instead of a solution that only looks valid.
#pragma once

#include <array>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "metrology/calibration/mirror.hpp"
#include "metrology/calibration/observations.hpp"
#include "metrology/calibration/sag.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

enum class BundleCost {
  kInverseRay,       // section 3, step 3 (default)
  kReprojection2D,   // conventional 2D reprojection with free intrinsics (Fig. 17 contrast)
};
const char* to_string(BundleCost cost);

enum class RobustLoss { kNone, kHuber, kCauchy };
const char* to_string(RobustLoss loss);

struct BundleOptions {
  BundleCost cost = BundleCost::kInverseRay;
  RobustLoss loss = RobustLoss::kHuber;
  // Residual size where the robust loss starts to down-weight: in mm on the
  // screen for kInverseRay (0.05 mm ~ 0.2 screen px), camera px for 2D.
  double loss_scale_mm = 0.05;
  double loss_scale_px = 0.5;
  int max_iterations = 200;
  double function_tolerance = 1e-12;
  double parameter_tolerance = 1e-12;
  double gradient_tolerance = 1e-14;
  int num_threads = 1;  // Ceres worker threads (metrology owns none by default)
  // kInverseRay: automatic instead of analytic derivatives (slower; the
  // tests use it to check the analytic Jacobian).
  bool autodiff = false;
  // Hold the screen pose fixed and fit only the mirrors (the stage flat).
  bool fix_screen = false;
  // 0: the screen's sag is held as given. >= 2 (kInverseRay only): the
  // adjustment also fits a sag increment, SagBasis of this degree over the
  // observed region, jointly with the poses. Its Jacobian is eq. 6's
  // relation (the residual moves by -z (dx, dy)/dz), so this is the
  // converged limit of alternating eq. 6 fits and adjustments.
  int sag_degree = 0;
  SagOptions sag;  // grid layout of the fitted sag
  // Under-determined when the smallest eigenvalue of the column-normalised
  // J^T J is below this fraction of the largest.
  double rank_tolerance = 1e-10;
  // The covariance's account of correlated residuals (docs/calibration.md
  // "Uncertainty"): neighbouring pixels' residuals are not independent
  // (the decode's structured errors, the mirror's figure, the lens), so
  // sigma0^2 (J^T J)^-1 with every pixel counted as independent overstates
  // the certainty. The reported covariance is the cluster-robust sandwich
  // (J^T J)^-1 (sum_c g_c g_c^T) (J^T J)^-1 C / (C - 1), g_c = J_c^T r_c,
  // over clusters of cluster_blocks x cluster_blocks blocks of each pose's
  // camera image. 0: the independent-residual covariance.
  int cluster_blocks = 8;
};

// Residual statistics of one pose at the solution. kInverseRay: in the
// screen plane (mm, and screen px through the pitch); kReprojection2D: the
// screen-plane numbers are those of the inverse ray trace through the
// solution's (changed) camera, and rms_camera_px is the 2D cost.
struct PoseResiduals {
  std::string name;
  std::size_t count = 0;
  double rms_mm = 0, rms_px = 0;        // RMS of |residual|
  double median_mm = 0, p95_mm = 0, max_mm = 0;
  Eigen::Vector2d mean_mm{0, 0};        // mean residual vector (systematic part)
  double rms_camera_px = 0;             // kReprojection2D only
};

// 1 sigma, from sigma0^2 (J^T J)^-1. Rotations are small-angle
// perturbations about the camera axes.
struct BundleUncertainty {
  double sigma0 = 0;                           // a posteriori residual std, mm (px for 2D)
  Eigen::Vector3d screen_rotation_deg{0, 0, 0};
  Eigen::Vector3d screen_translation_mm{0, 0, 0};
  std::vector<double> mirror_normal_deg;       // RMS angular error of each normal
  std::vector<double> mirror_distance_mm;
  std::array<double, 9> intrinsics{};          // kReprojection2D: fx fy cx cy k1 k2 p1 p2 k3
  std::vector<double> sag_coefficients;        // sag_degree >= 2, mm
  // sag_degree >= 2: 1 sigma of the fitted sag surface itself, RMS and
  // largest over the observed region (the eq. 6 relation leaves the sag
  // weakly determined where the rays meet the panel near normal incidence).
  double sag_rms_std_mm = 0, sag_max_std_mm = 0;
  // Covariance in the order [intrinsics (9, 2D only), screen rot (3),
  // screen t (3), per mirror (tilt a, tilt b, d), sag coefficients];
  // fixed blocks omitted. The cluster-robust one (BundleOptions::
  // cluster_blocks), which the 1-sigma values above come from.
  Eigen::MatrixXd covariance;
  // What the residuals' correlation does: the screen translation's
  // variance (trace) of `covariance` over that of sigma0^2 (J^T J)^-1,
  // and the number of clusters. 1 and 0 with cluster_blocks 0.
  double correlation_inflation = 1.0;
  int clusters = 0;
};

struct BundleSummary {
  bool converged = false;       // Ceres reported CONVERGENCE
  bool under_determined = false;
  std::string message;          // Ceres' termination message, or the degeneracy
  int iterations = 0;
  double initial_cost = 0, final_cost = 0;  // Ceres cost: 1/2 sum rho(r^2)
  double time_s = 0;
  double condition = 0;         // largest / smallest eigenvalue of normalised J^T J
  std::size_t residuals = 0, parameters = 0;
};

struct BundleResult {
  CameraModel camera;  // unchanged for kInverseRay
  ScreenModel screen;  // with sag_degree >= 2, its sag includes the fitted increment
  std::vector<MirrorPlane> mirrors;
  std::optional<SagBasis> sag_basis;       // sag_degree >= 2
  std::vector<double> sag_coefficients;    // the fitted increment, mm
  std::vector<PoseResiduals> residuals;
  // Per pose, per observation: the screen-plane residual (mm), hit - phase
  // matched point, along the screen's u and v axes.
  std::vector<std::vector<Eigen::Vector2f>> residual_mm;
  BundleUncertainty uncertainty;
  BundleSummary summary;
};

// Refines `screen` (pose; its sag is used as given) and `mirrors` (one per
// pose) from `poses`. Errors: sizes that disagree, an invalid start, a
// solver failure (kNumerical). An under-determined problem is NOT an
// error here: summary.under_determined says so (calibrate_screen() turns
// it into one).
Expected<BundleResult> bundle_adjust(const CameraModel& camera, const ScreenModel& screen,
                                     std::span<const MirrorPlane> mirrors, std::span<const PoseObservations> poses,
                                     const BundleOptions& options = {});

// The screen-plane residuals of a model (no optimisation): per pose and
// observation, hit - phase matched point in mm; NaN if the ray misses.
std::vector<std::vector<Eigen::Vector2f>> inverse_ray_residuals(const CameraModel& camera, const ScreenModel& screen,
                                                                std::span<const MirrorPlane> mirrors,
                                                                std::span<const PoseObservations> poses);
PoseResiduals residual_stats(const std::string& name, const std::vector<Eigen::Vector2f>& residual_mm,
                             const ScreenModel& screen);

// Residual maps for pictures (docs/calibration.md). On the camera grid:
// |residual| * scale at pixel (x, y) -> cell (x / stride, y / stride), NaN
// where there is no observation.
Image<float> residual_image(const PoseObservations& pose, const std::vector<Eigen::Vector2f>& residual_mm,
                            int camera_width, int camera_height, int stride, double scale = 1000.0);
// On the panel: |mean residual vector| * scale over all poses in bins of
// bin_px screen pixels (what stays fixed to the panel, e.g. its sag).
Image<float> screen_residual_image(std::span<const PoseObservations> poses,
                                   const std::vector<std::vector<Eigen::Vector2f>>& residual_mm,
                                   const ScreenModel& screen, int bin_px, double scale = 1000.0);

}  // namespace pmd
