#include "metrology/reconstruction/rc.hpp"

#include <chrono>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "metrology/core/limits.hpp"
#include "metrology/reconstruction/rc_kernels.hpp"
#include "metrology/reconstruction/sampling.hpp"

namespace pmd {

Status validate(const RcOptions& o) {
  if (!(o.grid.dx_mm > 0)) return invalid("grid.dx_mm", "spacing must be > 0");
  if (!(o.grid.dy_mm > 0)) return invalid("grid.dy_mm", "spacing must be > 0");
  if (o.grid.nx < 2 || o.grid.ny < 2) return invalid("grid", "needs at least 2x2 nodes");
  if (std::int64_t{o.grid.nx} * o.grid.ny > limits::kMaxGridNodes)
    return invalid("grid", std::to_string(o.grid.nx) + " x " + std::to_string(o.grid.ny) +
                               " nodes is above the limit of " + std::to_string(limits::kMaxGridNodes));
  if (!(o.aperture_mm > 0)) return invalid("aperture_mm", "must be > 0");
  if (o.max_rounds < 1 || o.max_rounds > 100) return invalid("iterations", "must be 1..100");
  if (!(o.tolerance_mm >= 0)) return invalid("tolerance_mm", "must be >= 0");
  if (!std::isfinite(o.seed_x_mm) || !std::isfinite(o.seed_y_mm) || !std::isfinite(o.seed_z_mm))
    return invalid("seed", "must be finite");
  return Status::Ok();
}

void rc_slopes(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen, const Map& height,
               Map* slope_x, Map* slope_y) {
  rc_slopes_with_margin(uv, camera, screen, height, 0.0, slope_x, slope_y);
}

namespace {

bool decoded(const ScreenCoordinates& uv, int x, int y) {
  return x >= 0 && y >= 0 && x < uv.u->width && y < uv.u->height && std::isfinite((*uv.u)(x, y)) &&
         std::isfinite((*uv.v)(x, y));
}

// Does every point within m (Chebyshev, camera px) of p have a complete
// bilinear cell, i.e. are the pixels floor(p - m) .. floor(p + m) + 1 on
// both axes decoded? That is the support sample_uv needs at least, so a
// node passing this still samples after any later shift of up to m.
bool cells_decoded(const ScreenCoordinates& uv, const Eigen::Vector2d& p, double m) {
  const double x0 = std::floor(p.x() - m), x1 = std::floor(p.x() + m) + 1;
  const double y0 = std::floor(p.y() - m), y1 = std::floor(p.y() + m) + 1;
  if (!(x0 >= 0 && y0 >= 0 && x1 < uv.u->width && y1 < uv.u->height)) return false;
  for (int y = static_cast<int>(y0); y <= static_cast<int>(y1); ++y)
    for (int x = static_cast<int>(x0); x <= static_cast<int>(x1); ++x)
      if (!decoded(uv, x, y)) return false;
  return true;
}

}  // namespace

void rc_slopes_with_margin(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen,
                           const Map& height, double margin_px, Map* slope_x, Map* slope_y) {
  using namespace reconstruction_detail;
  const Grid& g = height.grid;
  *slope_x = Map(g);
  *slope_y = Map(g);
  const Projector projection = projector(camera);
  const Reflector reflection = reflector(camera, screen);
  // A row at a time: its nodes' reprojections across the row (eq. 8), the
  // first round's margin per node, the phase match (the bicubic sampling)
  // across the nodes, then the slopes across those that matched (eq. 1).
  // Each node's numbers are those of project_world, sample_uv,
  // screen_point_camera and slopes_from_points.
  const auto nx = static_cast<std::size_t>(g.nx);
  std::vector<double> x(nx), z(nx), px(nx), py(nx), u(nx), v(nx), sag(nx, 0.0), sx(nx), sy(nx);
  std::vector<int> at(nx);
  std::vector<unsigned char> ok(nx);
  for (int j = 0; j < g.ny; ++j) {
    const double y = g.y(j);
    std::size_t n = 0;
    for (int i = 0; i < g.nx; ++i) {
      const double zi = height(i, j);
      if (!std::isfinite(zi)) continue;
      at[n] = i;
      x[n] = g.x(i);
      z[n++] = zi;
    }
    project_row(projection, x.data(), y, z.data(), n, px.data(), py.data());
    if (margin_px > 0) {  // the first round: only nodes well inside the data
      std::size_t kept = 0;
      for (std::size_t k = 0; k < n; ++k) {
        if (!cells_decoded(uv, Eigen::Vector2d(px[k], py[k]), margin_px)) continue;
        at[kept] = at[k];
        x[kept] = x[k];
        z[kept] = z[k];
        px[kept] = px[k];
        py[kept++] = py[k];
      }
      n = kept;
    }
    sample_uv_many(*uv.u, *uv.v, px.data(), py.data(), n, u.data(), v.data(), ok.data());
    std::size_t m = 0;  // the nodes that match, packed in front
    for (std::size_t k = 0; k < n; ++k) {
      if (!ok[k]) continue;
      u[m] = u[k];
      v[m] = v[k];
      if (screen.sag) sag[m] = screen.sag->at(u[m], v[m]);
      at[m] = at[k];
      x[m] = x[k];
      z[m++] = z[k];
    }
    slopes_row(reflection, x.data(), y, z.data(), u.data(), v.data(), sag.data(), m, sx.data(), sy.data());
    for (std::size_t k = 0; k < m; ++k) {
      (*slope_x)(at[k], j) = sx[k];
      (*slope_y)(at[k], j) = sy[k];
    }
  }
}

Expected<RcResult> reconstruct_rc(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen,
                                  const RcOptions& o, IntegrationCache* cache) {
  PMD_TRY(validate(o));
  PMD_TRY(validate(camera));
  PMD_TRY(validate(screen));
  if (!uv.u || !uv.v) return invalid("u", "decoded maps missing");
  if (uv.u->width != camera.width || uv.u->height != camera.height)
    return invalid("u", "decoded map is " + std::to_string(uv.u->width) + "x" + std::to_string(uv.u->height) +
                            ", the camera is " + std::to_string(camera.width) + "x" + std::to_string(camera.height));
  if (uv.v->width != uv.u->width || uv.v->height != uv.u->height) return invalid("v", "size differs from u");

  IntegrationCache local_cache(2);
  IntegrationCache* c = cache ? cache : &local_cache;

  // Seed plane inside the aperture.
  const double r2max = 0.25 * o.aperture_mm * o.aperture_mm;
  Map z(o.grid);
  for (int j = 0; j < o.grid.ny; ++j)
    for (int i = 0; i < o.grid.nx; ++i) {
      const double x = o.grid.x(i), y = o.grid.y(j);
      if (x * x + y * y <= r2max * (1 + 1e-12)) z(i, j) = o.seed_z_mm;
    }

  RcResult res;
  IntegrationOptions io;
  io.method = o.integrator;
  io.seed_x_mm = o.seed_x_mm;
  io.seed_y_mm = o.seed_y_mm;
  io.seed_z = o.seed_z_mm;
  io.islands = o.islands;
  Map sx, sy;
  for (int round = 1; round <= o.max_rounds; ++round) {
    const auto t0 = std::chrono::steady_clock::now();
    // The first round fixes the mask for all later ones: a node is kept only
    // if its reprojection sits margin_px inside the decoded data, so the
    // height updates (which move it by well under a pixel) do not push it
    // out and the cached factorization stays valid.
    rc_slopes_with_margin(uv, camera, screen, z, round == 1 ? o.mask_margin_px : 0.0, &sx, &sy);
    IntegrationReport rep;
    auto next = integrate(sx, sy, io, c, &rep);
    if (!next.ok()) {
      Error e = next.error();
      if (e.field == "slope_x" || e.field == "slope_y")
        return invalid("aperture", "no grid node reprojects onto decoded data (" + e.reason + ")");
      return e;
    }
    double max_change = 0, lo = INFINITY, hi = -INFINITY;
    for (std::size_t k = 0; k < z.v.size(); ++k) {
      const double a = z.v[k], b = next->v[k];
      if (!std::isfinite(a) || !std::isfinite(b)) continue;
      const double d = b - a;
      max_change = std::max(max_change, std::abs(d));
      lo = std::min(lo, d);
      hi = std::max(hi, d);
    }
    z = std::move(*next);
    RcRound r;
    r.round = round;
    r.max_change_mm = max_change;
    r.pv_change_mm = hi >= lo ? hi - lo : 0.0;
    r.nodes = rep.samples_used;
    r.cache_hit = rep.cache_hit;
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    res.rounds.push_back(r);
    res.integration = rep;
    if (o.on_round && !o.on_round(r))
      return Error{ErrorCode::kCancelled, "rounds", "stopped on request after round " + std::to_string(round)};
    if (max_change < o.tolerance_mm) {
      res.converged = true;
      break;
    }
  }
  // Slopes consistent with the returned heights.
  rc_slopes(uv, camera, screen, z, &res.slope_x, &res.slope_y);
  for (std::size_t k = 0; k < z.v.size(); ++k)
    if (!std::isfinite(z.v[k])) res.slope_x.v[k] = res.slope_y.v[k] = kNaN;
  res.height = std::move(z);
  return res;
}

}  // namespace pmd
