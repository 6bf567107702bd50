// Screen deformation from the bundle-adjustment residuals (paper eq. 6,
// Fig. 5). A pixel's ray meets the fitted screen plane at t while the
// phase-matched pixel sits at p on the deformed panel, a height z off the
// plane along its normal; in the screen frame the ray direction (dx, dy, dz)
// gives t - p = -z (dx, dy)/dz, so |t - p| = |z| tan(theta) (eq. 6) with
// the sign fixed by whether t - p runs along or against the ray's in-plane
// direction. Each observation's estimate z_i = -(D . w)/|w|^2 (D = t - p,
// w = (dx, dy)/dz) carries weight |w|^2 = tan^2(theta): near normal
// incidence the residual says nothing about z. A smooth surface (tensor
// Legendre polynomial) is fitted by weighted least squares and sampled as a
// SagGrid on the region of the panel the mirrors saw. Piston and tilt of
// the sag are indistinguishable from the screen pose, so the fit leaves
// them out (degree >= 2 terms only): the pose owns them.
#pragma once

#include <span>
#include <utility>
#include <vector>

#include "metrology/calibration/mirror.hpp"
#include "metrology/calibration/observations.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

struct SagOptions {
  int degree = 6;                 // Legendre terms P_i(u) P_j(v) with 2 <= i + j <= degree
  double node_spacing_px = 64.0;  // SagGrid node spacing, screen px
  double margin_px = 64.0;        // grid reaches this far beyond the observed region (then clamps)
  // Observations with |residual| beyond this many robust sigmas of the
  // fit's own residual are dropped (one re-fit).
  double outlier_sigma = 5.0;
};

struct SagFit {
  SagGrid grid;                      // total sag: the screen's previous sag plus this increment
  std::vector<double> coefficients;  // increment, mm, in the order of legendre_terms()
  double increment_pv_mm = 0;        // PV of the increment on the grid
  double pv_mm = 0;                  // PV of the total sag on the grid
  double fit_rms_mm = 0;             // weighted RMS of the eq. 6 heights about the fitted surface
  std::size_t used = 0, dropped = 0;
  // The observed region (screen px) and the normalisation of the basis.
  double u_min = 0, u_max = 0, v_min = 0, v_max = 0;
};

// (i, j) exponents of the basis for a degree.
std::vector<std::pair<int, int>> legendre_terms(int degree);

// The sag basis over the observed region of the panel: tensor Legendre
// polynomials P_i(u_hat) P_j(v_hat), 2 <= i + j <= degree, u_hat and v_hat
// running -1 .. 1 across the region.
struct SagBasis {
  std::vector<std::pair<int, int>> terms;
  double u_min = 0, u_max = 0, v_min = 0, v_max = 0;  // the observed region, screen px

  std::size_t size() const { return terms.size(); }
  // phi must hold size() values. (u, v) is clamped to the region.
  void eval(double u, double v, double* phi) const;
  double value(double u, double v, std::span<const double> coefficients) const;
};

// The basis of `degree` over the (u, v) bounding box of every observation.
Expected<SagBasis> sag_basis_for(std::span<const PoseObservations> poses, int degree);

// `screen`'s sag (or a new grid over the basis' region plus options.margin_px,
// nodes every options.node_spacing_px) plus basis . coefficients at its nodes.
SagGrid add_sag(const ScreenModel& screen, const SagBasis& basis, std::span<const double> coefficients,
                const SagOptions& options);

// Eq. 6 on every observation of the model (camera, screen with its current
// sag, mirrors) and the weighted fit. Errors: too few usable observations,
// a singular fit (the observed region is too small for the degree).
Expected<SagFit> fit_sag_from_residuals(const CameraModel& camera, const ScreenModel& screen,
                                        std::span<const MirrorPlane> mirrors, std::span<const PoseObservations> poses,
                                        const SagOptions& options = {});

// Piston-and-tilt-free version of a sag over a region: subtracts the
// least-squares plane (in u, v) of the grid nodes inside the region.
// Used to compare sags in the gauge the calibration reports.
SagGrid remove_plane(const SagGrid& sag, double u_min, double u_max, double v_min, double v_max);

}  // namespace pmd
