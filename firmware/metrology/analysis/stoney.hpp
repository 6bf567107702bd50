// Film stress from the substrate's curvature change (Stoney, paper eq. 2):
//
//   sigma = M_s t_s^2 / (6 t_f) * (kappa_post - kappa_pre),  M_s = E_s / (1 - nu_s)
//
// M_s biaxial modulus of the substrate (Pa), t_s substrate and t_f film
// thickness (mm), kappa curvature (1/mm, + = concave up). The result is in
// Pa, tensile positive: a tensile film bends the wafer concave up. Assumes
// t_f << t_s, uniform thin film, small deflection (Stoney's premises).
// sigma_x uses Kx = L/E, sigma_y Ky = N/G (eq. 15), sigma_mean the mean
// curvature H (eq. 14).
#pragma once

#include <span>
#include <string>
#include <string_view>

#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

struct Material {
  const char* name;         // lookup key, e.g. "si100"
  const char* description;
  double biaxial_modulus_pa;
  // The in-plane Poisson ratio where one describes the wafer (the non-local
  // model needs it, nonlocal.hpp); NaN where the table has none.
  double poisson = kNaN;
};

// Si(100): 180.5 GPa, Si(111): 229 GPa (the in-plane-isotropic biaxial
// moduli of those wafer orientations).
std::span<const Material> substrate_materials();

// By name, case-insensitive, punctuation ignored ("si100", "Si(100)",
// "si-111"). Unknown names: error "material" listing the known ones.
Expected<double> biaxial_modulus_pa(std::string_view material);
// The material's in-plane Poisson ratio; error "material" for an unknown
// name or one without a ratio in the table.
Expected<double> poisson_ratio(std::string_view material);
// E / (1 - nu). E must be finite and > 0 (field "youngs"), nu in (-1, 0.5)
// (field "poisson").
Expected<double> biaxial_modulus_pa(double youngs_modulus_pa, double poisson_ratio);

struct StoneyInputs {
  double biaxial_modulus_pa = 0.0;      // > 0
  double substrate_thickness_mm = 0.0;  // > 0, <= 20 (a wafer, in mm)
  double film_thickness_mm = 0.0;       // > 0, < substrate thickness
};

// Fields "biaxial_modulus", "substrate_thickness", "film_thickness".
Status validate(const StoneyInputs& in);

// M_s t_s^2 / (6 t_f) in Pa*mm: stress (Pa) per unit curvature (1/mm).
double stoney_factor_pa_mm(const StoneyInputs& in);

struct StressMaps {
  Map sigma_x;     // Pa, from delta Kx
  Map sigma_y;     // Pa, from delta Ky
  Map sigma_mean;  // Pa, from delta H
  // Principal values of the same Stoney map of the curvature-change tensor
  // (delta Kx, delta twist; delta twist, delta Ky): sigma_1 >= sigma_2, Pa,
  // and the direction of sigma_1, degrees from +x toward +y in (-90, 90].
  // NaN where a twist map has no data (a result stored before twist was read).
  Map sigma_1, sigma_2, angle_deg;
  // Standard uncertainties (1 sigma, Pa) of sigma_x, sigma_y and
  // sigma_mean: the factor times the pre's and the post's curvature
  // uncertainties in quadrature (independent captures). Empty maps when
  // either curvature carried none.
  struct Sigma {
    Map x, y, mean;
    // The calibration's part (pipeline/stress.cpp), Pa: one error shared by
    // every node, not in the maps; NaN when not known.
    double calibration_x = kNaN, calibration_y = kNaN, calibration_mean = kNaN;
    bool empty() const { return x.v.empty(); }
  } u;
};

// From the curvature of the bare (pre) and coated (post) wafer on one grid.
// Errors: inputs (see validate), "pre"/"post" maps inconsistent, "post" grid
// differs from "pre", kDegenerate "pre"/"post" when a map has no data or
// the two have no valid node in common.
Expected<StressMaps> stoney_stress(const CurvatureMaps& pre, const CurvatureMaps& post, const StoneyInputs& in);

// One map of curvature change (1/mm) to stress (Pa); field "curvature_change".
Expected<Map> stoney_stress(const Map& curvature_change_per_mm, const StoneyInputs& in);

struct StressSummaryOptions {
  // Centre values are the mean of the valid samples within this radius of
  // the wafer centre (0, 0). 0 = bilinear value at the centre. 15 mm: the
  // mean of a second derivative over a disc is set by the slopes on its
  // rim, so its noise falls as 1/radius; at 0.3 % intensity noise a 5 mm
  // disc scatters by 3 MPa on a 200 mm wafer, 15 mm by well under 1 MPa
  // (docs/accuracy.md). A uniform film gives the same value at any radius.
  double center_radius_mm = 15.0;
};

// Reporting units (MPa, mm), as a Toho FLX-style comparison needs them.
struct StressSummary {
  double stress_x_center_mpa = kNaN;     // sigma_x, centre value
  double stress_y_center_mpa = kNaN;     // sigma_y, centre value
  double stress_mean_center_mpa = kNaN;  // sigma_mean, centre value
  double stress_mean_mpa = kNaN;         // sigma_mean averaged over all valid nodes
  double stress_x_mean_mpa = kNaN;       // sigma_x averaged over all valid nodes
  double stress_y_mean_mpa = kNaN;       // sigma_y averaged over all valid nodes
  double stress_mean_std_mpa = kNaN;     // spread of sigma_mean over the valid nodes
  std::size_t valid_samples = 0;         // of sigma_mean
  Profile profile_x_mpa;                 // (x_mm, sigma_x MPa) along y = 0 (horizontal midline)
  Profile profile_y_mpa;                 // (y_mm, sigma_y MPa) along x = 0 (vertical midline)
};

// Errors: "center_radius" < 0; kDegenerate "stress" when sigma_mean is all NaN.
Expected<StressSummary> summarize_stress(const StressMaps& stress, const StressSummaryOptions& options = {});

}  // namespace pmd
