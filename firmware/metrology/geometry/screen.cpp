#include "metrology/geometry/screen.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include <Eigen/Dense>

#include "metrology/core/limits.hpp"

namespace pmd {

namespace {
struct Cell {
  int i, j;
  double fx, fy;
};
Cell locate(const SagGrid& s, double u, double v) {
  double gx = (u - s.u0) / s.du, gy = (v - s.v0) / s.dv;
  gx = std::clamp(gx, 0.0, static_cast<double>(s.nx - 1));
  gy = std::clamp(gy, 0.0, static_cast<double>(s.ny - 1));
  int i = std::min(static_cast<int>(gx), std::max(s.nx - 2, 0));
  int j = std::min(static_cast<int>(gy), std::max(s.ny - 2, 0));
  return {i, j, gx - i, gy - j};
}
}  // namespace

double SagGrid::at(double u, double v) const {
  const Cell c = locate(*this, u, v);
  auto z = [&](int i, int j) { return z_mm[static_cast<std::size_t>(j * nx + i)]; };
  const int i1 = std::min(c.i + 1, nx - 1), j1 = std::min(c.j + 1, ny - 1);
  return (1 - c.fy) * ((1 - c.fx) * z(c.i, c.j) + c.fx * z(i1, c.j)) +
         c.fy * ((1 - c.fx) * z(c.i, j1) + c.fx * z(i1, j1));
}

Eigen::Vector2d SagGrid::gradient(double u, double v) const {
  const Cell c = locate(*this, u, v);
  auto z = [&](int i, int j) { return z_mm[static_cast<std::size_t>(j * nx + i)]; };
  const int i1 = std::min(c.i + 1, nx - 1), j1 = std::min(c.j + 1, ny - 1);
  const double dzdx = (1 - c.fy) * (z(i1, c.j) - z(c.i, c.j)) + c.fy * (z(i1, j1) - z(c.i, j1));
  const double dzdy = (1 - c.fx) * (z(c.i, j1) - z(c.i, c.j)) + c.fx * (z(i1, j1) - z(i1, c.j));
  return {dzdx / du, dzdy / dv};
}

Status validate(const SagGrid& s, const char* prefix) {
  const std::string p(prefix);
  if (s.nx < 2 || s.ny < 2) return invalid(p + ".nx", "sag grid needs at least 2x2 nodes");
  if (!(s.du > 0) || !(s.dv > 0)) return invalid(p + ".du", "node spacing must be > 0");
  if (s.z_mm.size() != static_cast<std::size_t>(s.nx) * static_cast<std::size_t>(s.ny))
    return invalid(p + ".z_mm", "must hold nx*ny values");
  for (double z : s.z_mm)
    if (!std::isfinite(z)) return invalid(p + ".z_mm", "must be finite");
  return Status::Ok();
}

Status validate(const ScreenModel& s, const char* prefix) {
  const std::string p(prefix);
  if (s.width_px <= 0) return invalid(p + ".width_px", "must be a positive pixel count");
  if (s.height_px <= 0) return invalid(p + ".height_px", "must be a positive pixel count");
  // Pattern images of the panel's size are allocated from it.
  if (s.width_px > limits::kMaxImageSidePx || s.height_px > limits::kMaxImageSidePx ||
      std::int64_t{s.width_px} * s.height_px > limits::kMaxImagePixels)
    return invalid(p + (s.width_px > limits::kMaxImageSidePx ? ".width_px" : ".height_px"),
                   limits::image_size_problem(s.width_px, s.height_px));
  if (!(s.pitch_u_mm > 0) || !(s.pitch_v_mm > 0)) return invalid(p + ".pitch_mm", "must be two numbers > 0");
  const Eigen::Matrix3d RtR = s.R_sc.transpose() * s.R_sc;
  if (!s.R_sc.allFinite() || (RtR - Eigen::Matrix3d::Identity()).norm() > 1e-6 || s.R_sc.determinant() < 0)
    return invalid(p + ".R_sc", "must be a rotation matrix (orthonormal, det +1)");
  if (!s.t_sc.allFinite()) return invalid(p + ".t_sc_mm", "must be 3 finite numbers");
  if (s.sag) return validate(*s.sag, (p + ".sag").c_str());
  return Status::Ok();
}

Eigen::Vector3d screen_point_camera(const ScreenModel& s, double u, double v) {
  const double z = s.sag ? s.sag->at(u, v) : 0.0;
  return s.R_sc * Eigen::Vector3d(u * s.pitch_u_mm, v * s.pitch_v_mm, z) + s.t_sc;
}

std::optional<Eigen::Vector2d> intersect_screen(const ScreenModel& s, const Eigen::Vector3d& origin_c,
                                                const Eigen::Vector3d& dir_c) {
  const Eigen::Vector3d o = s.R_sc.transpose() * (origin_c - s.t_sc);
  const Eigen::Vector3d d = s.R_sc.transpose() * dir_c;
  if (std::abs(d.z()) < 1e-15) return std::nullopt;
  double t = -o.z() / d.z();
  if (s.sag) {
    // Newton on f(t) = o_z + t d_z - sag(u(t), v(t)).
    for (int it = 0; it < 30; ++it) {
      const double u = (o.x() + t * d.x()) / s.pitch_u_mm, v = (o.y() + t * d.y()) / s.pitch_v_mm;
      const double f = o.z() + t * d.z() - s.sag->at(u, v);
      const Eigen::Vector2d g = s.sag->gradient(u, v);
      const double fp = d.z() - (g.x() * d.x() / s.pitch_u_mm + g.y() * d.y() / s.pitch_v_mm);
      if (std::abs(fp) < 1e-15) return std::nullopt;
      const double step = f / fp;
      t -= step;
      if (std::abs(step) < 1e-12) break;
    }
  }
  if (!(t > 0)) return std::nullopt;
  return Eigen::Vector2d((o.x() + t * d.x()) / s.pitch_u_mm, (o.y() + t * d.y()) / s.pitch_v_mm);
}

}  // namespace pmd
