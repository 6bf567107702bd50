#include "sim/surface.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <numbers>

#include "json/json_fields.hpp"
#include "metrology/core/limits.hpp"

namespace pmd::sim {

using nlohmann::json;

namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr int kMaxPolyDegree = 24;

double to_rad(double deg) { return deg * std::numbers::pi / 180.0; }

bool finite(const HeightSlope& h) { return std::isfinite(h.z) && std::isfinite(h.zx) && std::isfinite(h.zy); }

// Rotated local coordinates about a centre; grad_back maps (d/dx', d/dy')
// back to (d/dx, d/dy).
struct Local {
  double xp, yp, c, s;
  Local(double x, double y, const Eigen::Vector2d& center, double angle_deg)
      : c(angle_deg == 0 ? 1.0 : std::cos(to_rad(angle_deg))), s(angle_deg == 0 ? 0.0 : std::sin(to_rad(angle_deg))) {
    const double dx = x - center.x(), dy = y - center.y();
    xp = c * dx + s * dy;
    yp = -s * dx + c * dy;
  }
  void grad_back(double gxp, double gyp, double& gx, double& gy) const {
    gx = gxp * c - gyp * s;
    gy = gxp * s + gyp * c;
  }
};

json xy(const Eigen::Vector2d& v) { return json::array({v.x(), v.y()}); }

}  // namespace

// ---------------------------------------------------------------- surfaces

HeightSlope Plane::eval(double x, double y) const { return {z0_mm + slope_x * x + slope_y * y, slope_x, slope_y}; }
json Plane::to_json() const { return {{"type", "plane"}, {"z0_mm", z0_mm}, {"slope_x", slope_x}, {"slope_y", slope_y}}; }

HeightSlope Sphere::eval(double x, double y) const {
  const double c = 1.0 / radius_mm;
  const double dx = x - center_mm.x(), dy = y - center_mm.y();
  const double r2 = dx * dx + dy * dy;
  const double q = 1.0 - c * c * r2;
  if (!(q > 0)) return {kNan, kNan, kNan};
  const double s = std::sqrt(q);
  // Stable form of R - sign(R) sqrt(R^2 - r^2).
  return {apex_z_mm + c * r2 / (1.0 + s), c * dx / s, c * dy / s};
}
json Sphere::to_json() const {
  return {{"type", "sphere"}, {"radius_mm", radius_mm}, {"apex_z_mm", apex_z_mm}, {"center_xy_mm", xy(center_mm)}};
}

HeightSlope Biconic::eval(double x, double y) const {
  const Local l(x, y, center_mm, angle_deg);
  const double cx = radius_x_mm == 0 ? 0.0 : 1.0 / radius_x_mm;
  const double cy = radius_y_mm == 0 ? 0.0 : 1.0 / radius_y_mm;
  const double A = cx * l.xp * l.xp + cy * l.yp * l.yp;
  const double ax = (1 + conic_x) * cx * cx, ay = (1 + conic_y) * cy * cy;
  const double q = 1.0 - ax * l.xp * l.xp - ay * l.yp * l.yp;
  if (!(q > 0)) return {kNan, kNan, kNan};
  const double s = std::sqrt(q);
  const double den = 1.0 + s;
  // d/dx' of A / (1 + s), with ds/dx' = -ax x' / s.
  const double gxp = (2 * cx * l.xp * den + A * ax * l.xp / s) / (den * den);
  const double gyp = (2 * cy * l.yp * den + A * ay * l.yp / s) / (den * den);
  HeightSlope h{apex_z_mm + A / den, 0, 0};
  l.grad_back(gxp, gyp, h.zx, h.zy);
  return h;
}
json Biconic::to_json() const {
  return {{"type", "biconic"},        {"radius_x_mm", radius_x_mm}, {"radius_y_mm", radius_y_mm},
          {"conic_x", conic_x},       {"conic_y", conic_y},         {"apex_z_mm", apex_z_mm},
          {"angle_deg", angle_deg},   {"center_xy_mm", xy(center_mm)}};
}

HeightSlope Saddle::eval(double x, double y) const {
  const Local l(x, y, center_mm, angle_deg);
  HeightSlope h{apex_z_mm + (l.xp * l.xp - l.yp * l.yp) / (2 * radius_mm), 0, 0};
  l.grad_back(l.xp / radius_mm, -l.yp / radius_mm, h.zx, h.zy);
  return h;
}
json Saddle::to_json() const {
  return {{"type", "saddle"}, {"radius_mm", radius_mm}, {"apex_z_mm", apex_z_mm}, {"angle_deg", angle_deg},
          {"center_xy_mm", xy(center_mm)}};
}

HeightSlope Polynomial::eval(double x, double y) const {
  const double X = x / norm_radius_mm, Y = y / norm_radius_mm;
  std::array<double, kMaxPolyDegree + 1> px{}, py{};
  px[0] = py[0] = 1.0;
  for (int k = 1; k <= kMaxPolyDegree; ++k) {
    px[static_cast<std::size_t>(k)] = px[static_cast<std::size_t>(k - 1)] * X;
    py[static_cast<std::size_t>(k)] = py[static_cast<std::size_t>(k - 1)] * Y;
  }
  auto pw = [](const std::array<double, kMaxPolyDegree + 1>& p, double base, int k) {
    if (k < 0) return 0.0;
    return k <= kMaxPolyDegree ? p[static_cast<std::size_t>(k)] : std::pow(base, k);
  };
  HeightSlope h;
  for (const Term& t : terms) {
    h.z += t.c_mm * pw(px, X, t.i) * pw(py, Y, t.j);
    if (t.i > 0) h.zx += t.c_mm * t.i * pw(px, X, t.i - 1) * pw(py, Y, t.j) / norm_radius_mm;
    if (t.j > 0) h.zy += t.c_mm * t.j * pw(px, X, t.i) * pw(py, Y, t.j - 1) / norm_radius_mm;
  }
  return h;
}
json Polynomial::to_json() const {
  json t = json::array();
  for (const Term& term : terms) t.push_back(json::array({term.i, term.j, term.c_mm}));
  return {{"type", "polynomial"}, {"norm_radius_mm", norm_radius_mm}, {"terms", t}};
}

HeightSlope Gaussian::eval(double x, double y) const {
  const double dx = x - center_mm.x(), dy = y - center_mm.y();
  const double s2 = sigma_mm * sigma_mm;
  const double z = amplitude_mm * std::exp(-(dx * dx + dy * dy) / (2 * s2));
  return {z, -z * dx / s2, -z * dy / s2};
}
json Gaussian::to_json() const {
  return {{"type", "gaussian"}, {"amplitude_mm", amplitude_mm}, {"sigma_mm", sigma_mm}, {"center_xy_mm", xy(center_mm)}};
}

namespace {
// Catmull-Rom weights and their derivatives for fraction t in [0, 1].
void cubic_weights(double t, double w[4], double dw[4]) {
  const double t2 = t * t, t3 = t2 * t;
  w[0] = 0.5 * (-t + 2 * t2 - t3);
  w[1] = 0.5 * (2 - 5 * t2 + 3 * t3);
  w[2] = 0.5 * (t + 4 * t2 - 3 * t3);
  w[3] = 0.5 * (-t2 + t3);
  dw[0] = 0.5 * (-1 + 4 * t - 3 * t2);
  dw[1] = 0.5 * (-10 * t + 9 * t2);
  dw[2] = 0.5 * (1 + 8 * t - 9 * t2);
  dw[3] = 0.5 * (-2 * t + 3 * t2);
}
// Cell index and fraction along one axis; `inside` false when clamped.
void cell(double g, int n, int& i, double& t, bool& inside) {
  inside = g >= 0 && g <= n - 1;
  g = std::clamp(g, 0.0, static_cast<double>(n - 1));
  i = std::min(static_cast<int>(g), n - 2);
  t = g - i;
}
}  // namespace

HeightSlope HeightMap::eval(double x, double y) const {
  const Grid& g = map.grid;
  int i = 0, j = 0;
  double tx = 0, ty = 0;
  bool in_x = false, in_y = false;
  cell((x - g.x0_mm) / g.dx_mm, g.nx, i, tx, in_x);
  cell((y - g.y0_mm) / g.dy_mm, g.ny, j, ty, in_y);
  double wx[4], dwx[4], wy[4], dwy[4];
  cubic_weights(tx, wx, dwx);
  cubic_weights(ty, wy, dwy);
  HeightSlope h;
  for (int b = 0; b < 4; ++b) {
    const int jj = std::clamp(j - 1 + b, 0, g.ny - 1);
    double row = 0, drow = 0;
    for (int a = 0; a < 4; ++a) {
      const double z = map(std::clamp(i - 1 + a, 0, g.nx - 1), jj);
      row += wx[a] * z;
      drow += dwx[a] * z;
    }
    h.z += wy[b] * row;
    h.zx += wy[b] * drow;
    h.zy += dwy[b] * row;
  }
  h.zx = in_x ? h.zx / g.dx_mm : 0.0;
  h.zy = in_y ? h.zy / g.dy_mm : 0.0;
  return h;
}
json HeightMap::to_json() const {
  const Grid& g = map.grid;
  return {{"type", "map"},
          {"grid", {{"x0_mm", g.x0_mm}, {"y0_mm", g.y0_mm}, {"dx_mm", g.dx_mm}, {"dy_mm", g.dy_mm}, {"nx", g.nx}, {"ny", g.ny}}},
          {"z_mm", map.v}};
}

HeightSlope Sum::eval(double x, double y) const {
  HeightSlope h;
  for (const SurfacePtr& t : terms) {
    const HeightSlope e = t->eval(x, y);
    h.z += e.z;
    h.zx += e.zx;
    h.zy += e.zy;
  }
  return h;
}
json Sum::to_json() const {
  json t = json::array();
  for (const SurfacePtr& s : terms) t.push_back(s->to_json());
  return {{"type", "sum"}, {"terms", t}};
}

// ---------------------------------------------------------------- intersection

std::optional<SurfaceHit> intersect_surface(const Surface& s, const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                                            double tol_mm) {
  if (!(d.z() < 0) || !o.allFinite() || !d.allFinite()) return std::nullopt;
  constexpr int kMaxIterations = 40;
  // Start on the horizontal plane at the height found below the z = 0 crossing.
  double t = -o.z() / d.z();
  const HeightSlope h0 = s.eval(o.x() + t * d.x(), o.y() + t * d.y());
  if (std::isfinite(h0.z)) t = (h0.z - o.z()) / d.z();
  SurfaceHit hit;
  for (int it = 0;; ++it) {
    hit.point = o + t * d;
    hit.hs = s.eval(hit.point.x(), hit.point.y());
    if (!finite(hit.hs)) return std::nullopt;
    const double f = hit.point.z() - hit.hs.z;
    hit.residual_mm = std::abs(f);
    hit.iterations = it;
    if (hit.residual_mm <= 1e-3 * tol_mm || it == kMaxIterations) break;
    const double fp = d.z() - (hit.hs.zx * d.x() + hit.hs.zy * d.y());
    if (!(std::abs(fp) > 1e-300)) return std::nullopt;
    t -= f / fp;
  }
  hit.t = t;
  // Converged, in front of the origin, and met from the side the normal
  // (-zx, -zy, 1) points to.
  const double fp = d.z() - (hit.hs.zx * d.x() + hit.hs.zy * d.y());
  if (!(hit.residual_mm <= tol_mm) || !(t > 0) || !(fp < 0)) return std::nullopt;
  return hit;
}

// ---------------------------------------------------------------- JSON

namespace {

Expected<Eigen::Vector2d> center_or_origin(const json& j, const std::string& path) {
  if (!jf::optional_member(j, "center_xy_mm")) return Eigen::Vector2d(0, 0);
  PMD_TRY_ASSIGN(std::vector<double> c, jf::numbers(j, "center_xy_mm", path, 2));
  return Eigen::Vector2d(c[0], c[1]);
}

Expected<double> nonzero(const json& j, const std::string& key, const std::string& path) {
  PMD_TRY_ASSIGN(double v, jf::number(j, key, path));
  if (v == 0) return invalid(jf::join(path, key), "must not be 0");
  return v;
}

Expected<SurfacePtr> read_map(const json& j, const std::string& path) {
  PMD_TRY_ASSIGN(const json* gj, jf::member(j, "grid", path));
  const std::string gp = jf::join(path, "grid");
  Grid g;
  PMD_TRY_ASSIGN(g.x0_mm, jf::number(*gj, "x0_mm", gp));
  PMD_TRY_ASSIGN(g.y0_mm, jf::number(*gj, "y0_mm", gp));
  PMD_TRY_ASSIGN(g.dx_mm, jf::number(*gj, "dx_mm", gp));
  PMD_TRY_ASSIGN(g.dy_mm, jf::number(*gj, "dy_mm", gp));
  PMD_TRY_ASSIGN(g.nx, jf::integer(*gj, "nx", gp));
  PMD_TRY_ASSIGN(g.ny, jf::integer(*gj, "ny", gp));
  if (!(g.dx_mm > 0)) return invalid(jf::join(gp, "dx_mm"), "must be > 0");
  if (!(g.dy_mm > 0)) return invalid(jf::join(gp, "dy_mm"), "must be > 0");
  if (g.nx < 2 || g.nx > 100000) return invalid(jf::join(gp, "nx"), "must be 2 .. 100000");
  if (g.ny < 2 || g.ny > 100000) return invalid(jf::join(gp, "ny"), "must be 2 .. 100000");
  if (std::int64_t{g.nx} * g.ny > limits::kMaxGridNodes)
    return invalid(jf::join(gp, "nx"), std::to_string(g.nx) + " x " + std::to_string(g.ny) +
                                           " nodes is above the limit of " + std::to_string(limits::kMaxGridNodes));
  // The values first: their count is bounded by the file, nx x ny is not
  // (a Map of the declared size was allocated here before the count was
  // compared: 100000 x 100000 nodes asked for 80 GB).
  PMD_TRY_ASSIGN(std::vector<double> z, jf::number_list(j, "z_mm", path));
  if (z.size() != g.size())
    return invalid(jf::join(path, "z_mm"), "must hold nx*ny = " + std::to_string(g.size()) + " values, got " +
                                               std::to_string(z.size()));
  Map m;
  m.grid = g;
  m.v = std::move(z);
  return SurfacePtr(std::make_shared<HeightMap>(std::move(m)));
}

Expected<SurfacePtr> read_polynomial(const json& j, const std::string& path) {
  auto p = std::make_shared<Polynomial>();
  PMD_TRY_ASSIGN(p->norm_radius_mm, jf::number_or(j, "norm_radius_mm", path, 1.0));
  if (!(p->norm_radius_mm > 0)) return invalid(jf::join(path, "norm_radius_mm"), "must be > 0");
  PMD_TRY_ASSIGN(const json* terms, jf::member(j, "terms", path));
  const std::string tp = jf::join(path, "terms");
  if (!terms->is_array()) return Error{ErrorCode::kFormat, tp, "must be an array of [i, j, c_mm]"};
  for (std::size_t k = 0; k < terms->size(); ++k) {
    const json& t = (*terms)[k];
    const std::string ep = jf::index(tp, k);
    if (!t.is_array() || t.size() != 3 || !t[0].is_number_integer() || !t[1].is_number_integer() || !t[2].is_number() ||
        !std::isfinite(t[2].get<double>()))
      return Error{ErrorCode::kFormat, ep, "must be [i, j, c_mm] with integer exponents i, j"};
    const long long i = t[0].get<long long>(), jj = t[1].get<long long>();
    if (i < 0 || jj < 0 || i > kMaxPolyDegree || jj > kMaxPolyDegree)
      return invalid(ep, "exponents must be 0 .. " + std::to_string(kMaxPolyDegree));
    p->terms.push_back({static_cast<int>(i), static_cast<int>(jj), t[2].get<double>()});
  }
  return SurfacePtr(std::move(p));
}

}  // namespace

Expected<SurfacePtr> surface_from_json(const json& j, const std::string& path) {
  if (!j.is_object()) return Error{ErrorCode::kFormat, path, "must be a JSON object"};
  PMD_TRY_ASSIGN(std::string type, jf::string(j, "type", path));
  if (type == "plane") {
    PMD_TRY_ASSIGN(double z0, jf::number_or(j, "z0_mm", path, 0.0));
    PMD_TRY_ASSIGN(double sx, jf::number_or(j, "slope_x", path, 0.0));
    PMD_TRY_ASSIGN(double sy, jf::number_or(j, "slope_y", path, 0.0));
    return SurfacePtr(std::make_shared<Plane>(z0, sx, sy));
  }
  if (type == "sphere") {
    PMD_TRY_ASSIGN(double R, nonzero(j, "radius_mm", path));
    PMD_TRY_ASSIGN(double apex, jf::number_or(j, "apex_z_mm", path, 0.0));
    PMD_TRY_ASSIGN(Eigen::Vector2d c, center_or_origin(j, path));
    return SurfacePtr(std::make_shared<Sphere>(R, apex, c));
  }
  if (type == "biconic") {
    auto b = std::make_shared<Biconic>();
    PMD_TRY_ASSIGN(b->radius_x_mm, jf::number(j, "radius_x_mm", path));
    PMD_TRY_ASSIGN(b->radius_y_mm, jf::number(j, "radius_y_mm", path));
    PMD_TRY_ASSIGN(b->conic_x, jf::number_or(j, "conic_x", path, 0.0));
    PMD_TRY_ASSIGN(b->conic_y, jf::number_or(j, "conic_y", path, 0.0));
    PMD_TRY_ASSIGN(b->apex_z_mm, jf::number_or(j, "apex_z_mm", path, 0.0));
    PMD_TRY_ASSIGN(b->angle_deg, jf::number_or(j, "angle_deg", path, 0.0));
    PMD_TRY_ASSIGN(b->center_mm, center_or_origin(j, path));
    return SurfacePtr(std::move(b));
  }
  if (type == "saddle") {
    auto s = std::make_shared<Saddle>();
    PMD_TRY_ASSIGN(s->radius_mm, nonzero(j, "radius_mm", path));
    PMD_TRY_ASSIGN(s->apex_z_mm, jf::number_or(j, "apex_z_mm", path, 0.0));
    PMD_TRY_ASSIGN(s->angle_deg, jf::number_or(j, "angle_deg", path, 0.0));
    PMD_TRY_ASSIGN(s->center_mm, center_or_origin(j, path));
    return SurfacePtr(std::move(s));
  }
  if (type == "polynomial") return read_polynomial(j, path);
  if (type == "gaussian") {
    PMD_TRY_ASSIGN(double A, jf::number(j, "amplitude_mm", path));
    PMD_TRY_ASSIGN(double sigma, jf::number(j, "sigma_mm", path));
    if (!(sigma > 0)) return invalid(jf::join(path, "sigma_mm"), "must be > 0");
    PMD_TRY_ASSIGN(Eigen::Vector2d c, center_or_origin(j, path));
    return SurfacePtr(std::make_shared<Gaussian>(A, sigma, c));
  }
  if (type == "map") return read_map(j, path);
  if (type == "sum") {
    PMD_TRY_ASSIGN(const json* terms, jf::member(j, "terms", path));
    const std::string tp = jf::join(path, "terms");
    if (!terms->is_array() || terms->empty()) return Error{ErrorCode::kFormat, tp, "must be a non-empty array of surfaces"};
    std::vector<SurfacePtr> parts;
    for (std::size_t k = 0; k < terms->size(); ++k) {
      PMD_TRY_ASSIGN(SurfacePtr p, surface_from_json((*terms)[k], jf::index(tp, k)));
      parts.push_back(std::move(p));
    }
    return SurfacePtr(std::make_shared<Sum>(std::move(parts)));
  }
  return invalid(jf::join(path, "type"), "unknown surface type \"" + type +
                                             "\" (expected plane, sphere, biconic, saddle, polynomial, gaussian, map or sum)");
}

}  // namespace pmd::sim
