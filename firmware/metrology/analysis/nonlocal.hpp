// Film stress beyond Stoney for a non-uniform film (docs/analysis.md
// "Non-uniform films"). Stoney's local formula holds for a uniform film
// only: where the film's stress varies, the curvature at a point depends on
// the stress everywhere (Huang, Rosakis and co-workers: Ngo, Feng, Huang,
// Rosakis, Brown, Int. J. Solids Struct. 2007). For a thin film
// (h_f << h_s) on a free Kirchhoff disc the film's force N = sigma_f h_f at
// the top surface is an eigen-moment m = N h_s / 2, and plate equilibrium
// with free edges gives
//   D lap^2 w = lap m,  so  D (kappa_xx + kappa_yy) - m = D H,  lap H = 0,
// and the free edge's zero total radial moment fixes H on the rim:
//   H(R, theta) = (1 - nu) kappa_thetatheta(R, theta).
// Hence, with Stoney's factor F = M_s h_s^2 / (6 h_f),
//   sigma_f = F / (1 + nu) [kappa_xx + kappa_yy - H],
// H the harmonic function with those rim values (a Fourier series in
// theta, (r / R)^n inside). A uniform film gives Stoney's sigma = F kappa;
// a non-uniform one adds the non-local H. The interfacial shear follows
// from the film's equilibrium, tau = h_f grad sigma_f.
#pragma once

#include "metrology/analysis/stoney.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

struct NonlocalOptions {
  double poisson = 0.28;        // the substrate's (in-plane) Poisson ratio
  double wafer_radius_mm = 150;  // where the free edge is
  // kappa_thetatheta on the rim: a straight-line fit along each ray over
  // radii [R - fit_inner_mm, R - fit_outer_mm] (inside the edge exclusion
  // and the rim's one-sided curvature fits), extrapolated to R.
  double fit_inner_mm = 20, fit_outer_mm = 5;
  int angles = 360, harmonics = 24;
};

// Fields "poisson", "wafer_radius_mm", "fit_inner_mm"/"fit_outer_mm",
// "angles", "harmonics".
Status validate(const NonlocalOptions& options);

struct NonlocalStress {
  Map sigma;               // Pa, the film's stress (equibiaxial to the theory's leading order)
  Map shear_x, shear_y;    // Pa, interfacial shear h_f d sigma / dx, dy
};

// From the curvature change (post - pre): Kx, Ky and the twist (1/mm, on
// one grid). Errors: the inputs' fields; kDegenerate "curvature" when a
// ray has too few samples in the rim band to extrapolate.
Expected<NonlocalStress> nonlocal_stress(const Map& kx, const Map& ky, const Map& kxy, const StoneyInputs& in,
                                         const NonlocalOptions& options);

}  // namespace pmd
