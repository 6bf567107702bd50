#include "metrology/analysis/sphere.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Dense>

namespace pmd {

namespace {

struct Centroid {
  double x = 0, y = 0, z = 0, scale = 1;
  std::size_t n = 0;
};

// Centroid and half-extent of the valid samples, so the fits run on
// O(1) coordinates.
Centroid centroid_of(const Map& m) {
  Centroid c;
  double sx = 0, sy = 0, sz = 0;
  for (int j = 0; j < m.grid.ny; ++j)
    for (int i = 0; i < m.grid.nx; ++i) {
      if (!m.valid(i, j)) continue;
      sx += m.grid.x(i);
      sy += m.grid.y(j);
      sz += m(i, j);
      ++c.n;
    }
  if (c.n == 0) return c;
  const double n = static_cast<double>(c.n);
  c.x = sx / n;
  c.y = sy / n;
  c.z = sz / n;
  double r2 = 0;
  for (int j = 0; j < m.grid.ny; ++j)
    for (int i = 0; i < m.grid.nx; ++i) {
      if (!m.valid(i, j)) continue;
      const double dx = m.grid.x(i) - c.x, dy = m.grid.y(j) - c.y;
      r2 = std::max(r2, dx * dx + dy * dy);
    }
  c.scale = r2 > 0 ? std::sqrt(r2) : 1.0;
  return c;
}

Status check_height(const Map& m) {
  if (m.grid.nx <= 0 || m.grid.ny <= 0) return invalid("height", "map is empty");
  if (m.v.size() != m.grid.size()) return invalid("height", "value count does not match its grid");
  return Status::Ok();
}

}  // namespace

Expected<SphereFit> fit_sphere(const Map& height, Map* residual) {
  if (Status s = check_height(height); !s) return s.error();
  const Centroid c = centroid_of(height);
  if (c.n < 4) return Error{ErrorCode::kDegenerate, "height", "a sphere needs at least 4 valid samples"};

  // Normal equations in scaled, centred coordinates (u, v, w) = (p - c)/scale.
  Eigen::Matrix4d A = Eigen::Matrix4d::Zero();
  Eigen::Vector4d b = Eigen::Vector4d::Zero();
  for (int j = 0; j < height.grid.ny; ++j)
    for (int i = 0; i < height.grid.nx; ++i) {
      if (!height.valid(i, j)) continue;
      const double u = (height.grid.x(i) - c.x) / c.scale;
      const double v = (height.grid.y(j) - c.y) / c.scale;
      const double w = (height(i, j) - c.z) / c.scale;
      const Eigen::Vector4d a(1.0, u, v, u * u + v * v + w * w);
      A.noalias() += a * a.transpose();
      b.noalias() += a * w;
    }
  // Equilibrate, then a rank-revealing solve.
  Eigen::Vector4d d;
  for (int k = 0; k < 4; ++k) d(k) = A(k, k) > 0 ? 1.0 / std::sqrt(A(k, k)) : 1.0;
  const Eigen::Matrix4d As = d.asDiagonal() * A * d.asDiagonal();
  Eigen::ColPivHouseholderQR<Eigen::Matrix4d> qr(As);
  qr.setThreshold(1e-12);
  if (qr.rank() < 4)
    return Error{ErrorCode::kDegenerate, "height", "the valid samples do not span an area (all on one line?)"};
  const Eigen::Vector4d q = d.asDiagonal() * qr.solve(d.asDiagonal() * b);

  SphereFit f;
  f.samples = c.n;
  // Sphere 2 q3 (u^2+v^2+w^2) - 2 w + 2 q1 u + 2 q2 v + 2 q0 = 0, i.e. centre
  // (-q1, -q2, 1) / (2 q3) and radius^2 = |centre|^2 - q0 / q3.
  //   1/R = 2 q3 / sqrt(1 + q1^2 + q2^2 - 4 q0 q3)   (signed like q3).
  const double disc = 1.0 + q(1) * q(1) + q(2) * q(2) - 4.0 * q(0) * q(3);
  if (!(disc > 0.0)) return Error{ErrorCode::kNumerical, "height", "sphere fit has no real radius"};
  const double kappa_scaled = 2.0 * q(3) / std::sqrt(disc);
  f.curvature_per_mm = kappa_scaled / c.scale;
  const double inf = std::numeric_limits<double>::infinity();
  if (q(3) != 0.0) {
    const double cz = 1.0 / (2.0 * q(3));
    f.radius_mm = 1.0 / f.curvature_per_mm;
    f.center_x_mm = c.x - q(1) * cz * c.scale;
    f.center_y_mm = c.y - q(2) * cz * c.scale;
    f.center_z_mm = c.z + cz * c.scale;
  } else {
    f.radius_mm = inf;
    f.center_x_mm = f.center_y_mm = 0.0;
    f.center_z_mm = inf;
  }

  // Residuals: signed distance to the sphere (or plane), positive on +z side.
  if (residual) *residual = Map(height.grid);
  double s2 = 0, lo = inf, hi = -inf;
  const double n_plane = std::sqrt(1.0 + q(1) * q(1) + q(2) * q(2));
  for (int j = 0; j < height.grid.ny; ++j)
    for (int i = 0; i < height.grid.nx; ++i) {
      if (!height.valid(i, j)) continue;
      const double x = height.grid.x(i), y = height.grid.y(j), z = height(i, j);
      double r;
      if (std::abs(f.curvature_per_mm) * c.scale > 1e-9) {
        const double dx = x - f.center_x_mm, dy = y - f.center_y_mm, dz = z - f.center_z_mm;
        const double dist = std::sqrt(dx * dx + dy * dy + dz * dz);
        // Concave up (R > 0, centre above): a point above the surface is closer to the centre.
        r = (std::abs(f.radius_mm) - dist) * (f.radius_mm > 0 ? 1.0 : -1.0);
      } else {
        // Effectively flat: vertical distance to the plane part, normalised.
        const double u = (x - c.x) / c.scale, v = (y - c.y) / c.scale, w = (z - c.z) / c.scale;
        r = (w - q(0) - q(1) * u - q(2) * v - q(3) * (u * u + v * v + w * w)) * c.scale / n_plane;
      }
      if (residual) (*residual)(i, j) = r;
      s2 += r * r;
      lo = std::min(lo, r);
      hi = std::max(hi, r);
    }
  f.residual_rms_mm = std::sqrt(s2 / static_cast<double>(c.n));
  f.residual_pv_mm = hi - lo;
  return f;
}

Expected<Plane> fit_plane(const Map& height) {
  if (Status s = check_height(height); !s) return s.error();
  const Centroid c = centroid_of(height);
  if (c.n < 3) return Error{ErrorCode::kDegenerate, "height", "a plane needs at least 3 valid samples"};
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (int j = 0; j < height.grid.ny; ++j)
    for (int i = 0; i < height.grid.nx; ++i) {
      if (!height.valid(i, j)) continue;
      const Eigen::Vector3d a(1.0, (height.grid.x(i) - c.x) / c.scale, (height.grid.y(j) - c.y) / c.scale);
      A.noalias() += a * a.transpose();
      b.noalias() += a * (height(i, j) - c.z);
    }
  Eigen::ColPivHouseholderQR<Eigen::Matrix3d> qr(A);
  qr.setThreshold(1e-12);
  if (qr.rank() < 3)
    return Error{ErrorCode::kDegenerate, "height", "the valid samples do not span an area (all on one line?)"};
  const Eigen::Vector3d p = qr.solve(b);
  Plane pl;
  pl.slope_x = p(1) / c.scale;
  pl.slope_y = p(2) / c.scale;
  pl.z0_mm = c.z + p(0) - pl.slope_x * c.x - pl.slope_y * c.y;
  return pl;
}

}  // namespace pmd

