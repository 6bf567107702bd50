// Curvature from measured slopes (paper section 6.2, eqs. 14 and 15).
//
// Input: the slope maps sx = dz/dx and sy = dz/dy (dimensionless) on one
// grid, heights in mm, so curvatures come out in 1/mm. Sign convention
// (DESIGN.md): positive when the surface is concave up (centre below the
// edge as seen from the camera, z up), so z = r^2/(2R) with R > 0 has
// curvature +1/R.
//
// The second derivatives are the gradients of least-squares planes fitted
// to each slope map over a window x window block of grid nodes around every
// node, using only the valid samples inside it (both slopes finite). A node
// gets a value only where its own slopes are valid (holes are not filled)
// and the valid samples of its window determine the fit well enough: by
// default their spread along each axis must be at least that of a quadrant
// of the window (the node at the corner of a convex boundary), so near a
// hole or the wafer edge the fit is one-sided rather than dropped, and its
// noise is at most 2.9x the interior's for window 5.
#pragma once

#include <string>

#include "metrology/core/isa.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

struct CurvatureOptions {
  // Nodes per side of the local fit window; odd, >= 3. 5 on a 0.5 mm grid
  // smooths over 2.5 mm.
  int window = 5;
  // 0 = automatic: the valid samples' centred second moment along each
  // axis must be at least a (h+1) x (h+1) quadrant's, (h+1)^2 h (h+2) / 12
  // with h = window / 2 (6 for window 5). Given (3 .. window*window): the
  // fewest valid samples in a window instead, which must span both axes.
  int min_samples = 0;
};

// Checks window and min_samples; names the field.
Status validate(const CurvatureOptions& options);

// Resolution (docs/analysis.md "Resolution"): the support of the
// estimator, window x grid spacing. The window for a resolution is the odd
// number of nodes nearest resolution / grid (a tie: the smaller), at least 3. Refused, naming
// `field`: a resolution below two grid nodes, above `max_mm` (the wafer
// radius), or one that needs a window above 101 nodes.
Expected<int> curvature_window_for(double resolution_mm, double grid_mm, double max_mm, const std::string& field);
inline double curvature_support_mm(int window, double grid_mm) { return window * grid_mm; }

// Standard uncertainties (1 sigma) of Kx, Ky and H, 1/mm (curvature_sigma).
struct CurvatureSigma {
  Map kx, ky, mean;
  bool empty() const { return kx.v.empty(); }
};

// All maps on the slopes' grid, 1/mm (gaussian: 1/mm^2), NaN = no data.
struct CurvatureMaps {
  Map kx;        // L/E: normal curvature along x (eq. 15)
  Map ky;        // N/G: normal curvature along y (eq. 15)
  Map mean;      // H = (EN + GL - 2FM) / (2(EG - F^2))  (eq. 14)
  Map gaussian;  // K = (LN - M^2) / (EG - F^2)
  Map k1;        // principal curvatures H +- sqrt(H^2 - K), k1 >= k2
  Map k2;
  // Twist: (E M - F L) / (E sqrt(EG - F^2)), the geodesic torsion of the x
  // direction (off-diagonal of the second fundamental form in the orthonormal
  // frame e1 = r_x/|r_x|, e2 normal to e1 in the tangent plane). Zero on a
  // sphere, z_xy for small slopes; z = xy/R has twist 1/R at the origin.
  Map twist;
  // Their uncertainty where it was computed (process_decoded, or read back
  // from a result that has it); empty maps otherwise.
  CurvatureSigma u;
};

// Fundamental forms from the derivatives at one point:
//   E = 1 + zx^2, F = zx zy, G = 1 + zy^2, W = sqrt(1 + zx^2 + zy^2),
//   L = zxx / W, M = zxy / W, N = zyy / W.
struct PointCurvature {
  double kx, ky, mean, gaussian, k1, k2, twist;
};
PointCurvature curvature_at(double zx, double zy, double zxx, double zxy, double zyy);

// Noise propagation for the interior (full windows, small slopes): the
// standard deviation of Kx, Ky and H per unit standard deviation of white,
// independent slope noise in sx and sy, in 1/mm. For Kx it is
// 1 / (dx sqrt(window * sum_{d=-h..h} d^2)), h = window / 2 (dy for Ky);
// H = (Kx + Ky) / 2 adds the two in quadrature. E.g. window 5 on 0.5 mm:
// 1 urad of slope noise gives 0.28e-3 1/m in Kx.
struct CurvatureNoiseGain {
  double kx_per_mm, ky_per_mm, mean_per_mm;
};
CurvatureNoiseGain curvature_noise_gain(const Grid& grid, const CurvatureOptions& options = {});

// With the slopes' standard uncertainties (rc_slope_sigma: independent per
// node, for smooth weightings) also `u`, the 1-sigma of kx, ky and mean at
// every node with a value (docs/analysis.md "Uncertainty"): the fitted
// gradient along u has variance s^2 c11 / det for a uniform sample
// variance s^2 over its window; with the variance varying, the window's
// mean is used. Kx and Ky are the two slope maps' gradients along
// different axes, whose weights are odd in different offsets, so their
// covariance vanishes for a full window: the mean's sigma adds them in
// quadrature. Small slopes: the 1 / (W E) factors (below 1 + 1e-5 for
// slopes of 3 mrad) are left out.
// Errors: "sx"/"sy" empty or of different grids, grid spacing not > 0,
// options invalid (see validate), "sx_sigma"/"sy_sigma" not on the slopes'
// grid, and kDegenerate "sx" when no node gets a value.
Expected<CurvatureMaps> curvature_from_slopes(const Map& sx, const Map& sy, const CurvatureOptions& options = {},
                                              const Map* sx_sigma = nullptr, const Map* sy_sigma = nullptr);
// The same with the window sums built for the given instruction set (the
// one above: the widest this CPU runs); every set gives the same bits.
Expected<CurvatureMaps> curvature_from_slopes(const Map& sx, const Map& sy, const CurvatureOptions& options,
                                              const Map* sx_sigma, const Map* sy_sigma, cpu::Isa isa);

}  // namespace pmd
