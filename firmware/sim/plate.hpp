// A substrate bent by a film of non-uniform stress: the simulator's own
// plate solver, independent of any stress-from-curvature formula (the
// non-local model's test checks the formula against it; docs/analysis.md
// "Non-uniform films").
//
// Kirchhoff plate of thickness h_s, a free disc of the wafer's diameter,
// loaded by the film's force per length N(x, y) = sigma_f h_f acting at
// its top surface: an eigen-moment m = N h_s / 2 (isotropic), so that the
// total moment M_el + m I is in equilibrium with free edges. Solved as the
// minimum of the plate energy
//   integral D/2 [(w_xx + w_yy)^2 - 2 (1 - nu)(w_xx w_yy - w_xy^2)] - m (w_xx + w_yy)
// with central differences on a square grid over the nodes whose 3 x 3
// neighbourhood lies in the disc (the free edge is the energy's natural
// boundary condition; nothing is imposed there), the rigid motions
// (piston, tilts) removed. A uniform N gives the Stoney sphere.
#pragma once

#include <functional>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd::sim {

struct FilmPlate {
  double diameter_mm = 300.0;
  double grid_mm = 1.0;
  double youngs_pa = 130e9, poisson = 0.28;  // the substrate
  double substrate_thickness_mm = 0.775;
  // The film's force per length, N/mm (sigma_f in Pa times h_f in mm / 1e6 ... any
  // consistent unit: w scales with it), at (x, y) in mm.
  std::function<double(double x_mm, double y_mm)> film_force;
};

// The deflection w (mm, z up, + = concave up for a tensile film), NaN
// outside the disc; zero mean, zero mean tilt. Errors: the fields in range.
Expected<Map> solve_film_plate(const FilmPlate& plate);

}  // namespace pmd::sim
