#include "metrology/analysis/verification.hpp"

#include <cmath>
#include <cstdio>

namespace pmd {

namespace {

std::string format(const char* fmt, double a, double b) {
  char buf[200];
  std::snprintf(buf, sizeof buf, fmt, a, b);
  return buf;
}

}  // namespace

Status validate_sphere_reference(double nominal_radius_mm, const SphereTolerance& tol) {
  if (!std::isfinite(nominal_radius_mm) || nominal_radius_mm == 0.0)
    return invalid("nominal_radius_mm", "must be finite and non-zero (> 0 concave, < 0 convex)");
  if (!(tol.max_radius_error_pct >= 0)) return invalid("max_radius_error_pct", "must be >= 0");
  if (!(tol.max_pv_um >= 0)) return invalid("max_pv_um", "must be >= 0");
  if (!(tol.max_rms_um >= 0)) return invalid("max_rms_um", "must be >= 0");
  return Status::Ok();
}

Expected<SphereVerification> verify_reference_sphere(const Map& height, double nominal_radius_mm,
                                                     const SphereTolerance& tol) {
  PMD_TRY(validate_sphere_reference(nominal_radius_mm, tol));
  SphereVerification v;
  v.nominal_radius_mm = nominal_radius_mm;
  PMD_TRY_ASSIGN(v.fit, fit_sphere(height, &v.residual_mm));
  v.radius_error_mm = v.fit.radius_mm - nominal_radius_mm;
  v.radius_error_pct = 100.0 * v.radius_error_mm / std::abs(nominal_radius_mm);
  v.pv_um = v.fit.residual_pv_mm * 1e3;
  v.rms_um = v.fit.residual_rms_mm * 1e3;
  // A sphere of the wrong sign is not "a large radius error": say so.
  auto exceeds = [&v](const char* tolerance, std::string line) {
    v.exceeded.push_back(tolerance);
    v.failures.push_back(std::move(line));
  };
  if (!(v.fit.radius_mm * nominal_radius_mm > 0))
    exceeds("max_radius_error_pct", format("radius %.3f mm has the other sign than the nominal %.3f mm (concave > 0)",
                                           v.fit.radius_mm, nominal_radius_mm));
  else if (!(std::abs(v.radius_error_pct) <= tol.max_radius_error_pct))
    exceeds("max_radius_error_pct", format("radius error %+.4f %% exceeds %.4f %%", v.radius_error_pct, tol.max_radius_error_pct));
  if (!(v.pv_um <= tol.max_pv_um))
    exceeds("max_pv_um", format("residual PV %.4f um exceeds %.4f um", v.pv_um, tol.max_pv_um));
  if (!(v.rms_um <= tol.max_rms_um))
    exceeds("max_rms_um", format("residual RMS %.4f um exceeds %.4f um", v.rms_um, tol.max_rms_um));
  return v;
}

}  // namespace pmd
