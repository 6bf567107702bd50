#include "metrology/reconstruction/oc.hpp"

#include <chrono>
#include <cmath>

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include "metrology/reconstruction/deflectometry.hpp"

namespace pmd {

Expected<OcResult> reconstruct_oc(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen,
                                  const OcOptions& o) {
  PMD_TRY(validate(camera));
  PMD_TRY(validate(screen));
  if (!uv.u || !uv.v || uv.u->width != camera.width || uv.u->height != camera.height)
    return invalid("u", "decoded maps must be on the camera grid");
  if (o.rounds < 1) return invalid("iterations", "must be >= 1");
  const int W = camera.width, H = camera.height;
  const Eigen::Vector3d C = camera.center_w();
  const Eigen::Matrix3d R_cw = camera.R_wc.transpose();

  // Pixels used, their rays, screen points and the lattice index.
  std::vector<int> index(static_cast<std::size_t>(W) * static_cast<std::size_t>(H), -1);
  std::vector<Eigen::Vector3d> ray, S;
  OcResult res;
  const double r2 = 0.25 * o.aperture_mm * o.aperture_mm;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const float u = (*uv.u)(x, y), v = (*uv.v)(x, y);
      if (!std::isfinite(u) || !std::isfinite(v)) continue;
      const Eigen::Vector3d d = pixel_ray_world(camera, {x, y});
      if (!(d.z() < 0)) continue;
      const double t = (o.seed_z_mm - C.z()) / d.z();
      const Eigen::Vector3d P = C + t * d;
      if (P.x() * P.x() + P.y() * P.y() > r2 || P.x() < o.x_min_mm || P.x() > o.x_max_mm || P.y() < o.y_min_mm ||
          P.y() > o.y_max_mm)
        continue;
      index[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)] =
          static_cast<int>(ray.size());
      ray.push_back(d);
      S.push_back(R_cw * (screen_point_camera(screen, u, v) - camera.t_wc));
      res.points.push_back(P);
      res.pixels.emplace_back(x, y);
    }
  const int n = static_cast<int>(ray.size());
  if (n < 3) return invalid("aperture", "fewer than 3 decoded pixels inside the aperture");

  // Lattice edges (right and down neighbours) and the seed pixel.
  std::vector<std::pair<int, int>> edges;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int a = index[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)];
      if (a < 0) continue;
      if (x + 1 < W) {
        const int b = index[static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x + 1)];
        if (b >= 0) edges.emplace_back(a, b);
      }
      if (y + 1 < H) {
        const int b = index[static_cast<std::size_t>(y + 1) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x)];
        if (b >= 0) edges.emplace_back(a, b);
      }
    }
  int seed = 0;
  double best = INFINITY;
  for (int k = 0; k < n; ++k) {
    const double d2 = std::pow(res.points[static_cast<std::size_t>(k)].x() - o.seed_x_mm, 2) +
                      std::pow(res.points[static_cast<std::size_t>(k)].y() - o.seed_y_mm, 2);
    if (d2 < best) {
      best = d2;
      seed = k;
    }
  }

  std::vector<Eigen::Vector2d> slope(static_cast<std::size_t>(n));
  for (int round = 1; round <= o.rounds; ++round) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < n; ++k)
      slope[static_cast<std::size_t>(k)] =
          slopes_from_points(res.points[static_cast<std::size_t>(k)], C, S[static_cast<std::size_t>(k)]);
    // Least squares over the lattice edges: z_b - z_a = trapezoid of the
    // slopes along the edge's actual (dx, dy); the seed row pins z_seed.
    std::vector<Eigen::Triplet<double>> trip;
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n);
    auto add = [&](int r, int c, double w) { trip.emplace_back(r, c, w); };
    for (const auto& [a, b] : edges) {
      const auto ia = static_cast<std::size_t>(a), ib = static_cast<std::size_t>(b);
      const Eigen::Vector2d dxy = res.points[ib].head<2>() - res.points[ia].head<2>();
      const double g = 0.5 * (slope[ia] + slope[ib]).dot(dxy);
      const double w = 1.0 / dxy.squaredNorm();  // equations in slope units
      add(a, a, w);
      add(b, b, w);
      add(a, b, -w);
      add(b, a, -w);
      rhs[a] -= w * g;
      rhs[b] += w * g;
    }
    const double pin = 1.0;
    add(seed, seed, pin);
    rhs[seed] += pin * o.seed_z_mm;
    Eigen::SparseMatrix<double> A(n, n);
    A.setFromTriplets(trip.begin(), trip.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
    if (solver.info() != Eigen::Success) return Error{ErrorCode::kNumerical, "oc", "factorization failed"};
    const Eigen::VectorXd z = solver.solve(rhs);
    // Eq. 7: slide each point along its ray to the new height.
    double max_change = 0, lo = INFINITY, hi = -INFINITY;
    for (int k = 0; k < n; ++k) {
      Eigen::Vector3d& P = res.points[static_cast<std::size_t>(k)];
      const double dz = z[k] - P.z();
      max_change = std::max(max_change, std::abs(dz));
      lo = std::min(lo, dz);
      hi = std::max(hi, dz);
      const Eigen::Vector3d& d = ray[static_cast<std::size_t>(k)];
      P = C + (z[k] - C.z()) / d.z() * d;
    }
    RcRound r;
    r.round = round;
    r.max_change_mm = max_change;
    r.pv_change_mm = hi - lo;
    r.nodes = static_cast<std::size_t>(n);
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    res.rounds.push_back(r);
  }
  return res;
}

}  // namespace pmd
