// Wafer front surfaces for the optical forward model: z = h(x, y) in the
// world (stage) frame W, millimetres, with the analytic gradient. Surfaces
// are immutable after construction and shared between scenes and threads
// (SurfacePtr = shared_ptr<const Surface>).
//
// Signs follow DESIGN.md: a surface that is concave up (centre below the
// edge seen from the camera) has positive curvature; Sphere and Biconic
// radii are positive for concave up.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd::sim {

// Height and slopes at one point: z, dz/dx, dz/dy. Non-finite where the
// surface is undefined (e.g. outside a sphere's radius).
struct HeightSlope {
  double z = 0, zx = 0, zy = 0;
};

class Surface {
 public:
  virtual ~Surface() = default;
  virtual HeightSlope eval(double x_mm, double y_mm) const = 0;
  // The surface's block of the scene JSON; surface_from_json() reads it back.
  virtual nlohmann::json to_json() const = 0;

  double height(double x_mm, double y_mm) const { return eval(x_mm, y_mm).z; }
  Eigen::Vector2d gradient(double x_mm, double y_mm) const {
    const HeightSlope h = eval(x_mm, y_mm);
    return {h.zx, h.zy};
  }
};

using SurfacePtr = std::shared_ptr<const Surface>;

// z = z0 + slope_x x + slope_y y.
struct Plane final : Surface {
  double z0_mm = 0, slope_x = 0, slope_y = 0;
  explicit Plane(double z0 = 0, double sx = 0, double sy = 0) : z0_mm(z0), slope_x(sx), slope_y(sy) {}
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// Sphere of signed radius R through (centre, apex_z):
// z = apex + R - sign(R) sqrt(R^2 - r^2); R > 0 is concave up (bowl).
struct Sphere final : Surface {
  double radius_mm = 1e9, apex_z_mm = 0;
  Eigen::Vector2d center_mm{0, 0};
  explicit Sphere(double R, double apex = 0, Eigen::Vector2d c = {0, 0}) : radius_mm(R), apex_z_mm(apex), center_mm(c) {}
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// Biconic (anamorphic conic) about `center_mm`, principal axes rotated by
// angle_deg from x toward y: with c = 1/R per axis (R = 0 means flat),
// z = apex + (cx x'^2 + cy y'^2) / (1 + sqrt(1 - (1+kx) cx^2 x'^2 - (1+ky) cy^2 y'^2)).
// kx = ky = 0 is a toroid-like biconic; Rx = Ry, k = 0 is the sphere.
struct Biconic final : Surface {
  double radius_x_mm = 0, radius_y_mm = 0;  // 0 = flat along that axis
  double conic_x = 0, conic_y = 0;
  double apex_z_mm = 0, angle_deg = 0;
  Eigen::Vector2d center_mm{0, 0};
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// z = apex + (x'^2 - y'^2) / (2 R), axes rotated by angle_deg about center.
struct Saddle final : Surface {
  double radius_mm = 1e9, apex_z_mm = 0, angle_deg = 0;
  Eigen::Vector2d center_mm{0, 0};
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// Freeform polynomial z = sum c_ij (x/rho)^i (y/rho)^j, c in mm, rho =
// norm_radius_mm (1 mm gives raw coefficients in mm^(1-i-j)).
struct Polynomial final : Surface {
  struct Term {
    int i = 0, j = 0;
    double c_mm = 0;
  };
  std::vector<Term> terms;
  double norm_radius_mm = 1.0;
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// Isotropic Gaussian bump z = A exp(-|p - c|^2 / (2 sigma^2)); A < 0 is a dip.
struct Gaussian final : Surface {
  double amplitude_mm = 0, sigma_mm = 1;
  Eigen::Vector2d center_mm{0, 0};
  Gaussian(double A, double sigma, Eigen::Vector2d c) : amplitude_mm(A), sigma_mm(sigma), center_mm(c) {}
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// A sampled height map, interpolated by cubic convolution (Keys, a = -0.5,
// i.e. Catmull-Rom): C1, so slopes are continuous. Edge nodes are
// replicated; outside the grid the height is that of the nearest grid
// point (slopes 0 there), so the map should cover the wafer.
struct HeightMap final : Surface {
  Map map;  // every value finite
  explicit HeightMap(Map m) : map(std::move(m)) {}
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// The sum of any surfaces (e.g. bow + die-scale bumps).
struct Sum final : Surface {
  std::vector<SurfacePtr> terms;
  explicit Sum(std::vector<SurfacePtr> t) : terms(std::move(t)) {}
  HeightSlope eval(double x, double y) const override;
  nlohmann::json to_json() const override;
};

// Reads a surface block ({"type": "sphere", ...}); errors name the key path
// under `path` (e.g. "surface.terms[1].radius_mm").
Expected<SurfacePtr> surface_from_json(const nlohmann::json& j, const std::string& path);

// Where origin + t*dir (world frame, t > 0) meets z = h(x, y): Newton on
// f(t) = o_z + t d_z - h(o_x + t d_x, o_y + t d_y) (paper eq. 9), started at
// the plane through the surface height below the ray's z = 0 crossing.
struct SurfaceHit {
  double t = 0;
  Eigen::Vector3d point{0, 0, 0};
  HeightSlope hs;
  double residual_mm = 0;  // |f(t)| at the returned point
  int iterations = 0;
};
// Empty if the ray does not go down, Newton leaves the surface's domain or
// the residual does not reach tol_mm.
std::optional<SurfaceHit> intersect_surface(const Surface& s, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                                            double tol_mm = 1e-9);

}  // namespace pmd::sim
