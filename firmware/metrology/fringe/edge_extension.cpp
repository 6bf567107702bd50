#include "metrology/fringe/edge_extension.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

#include <Eigen/Dense>

namespace pmd {

namespace {

// Candidates are handled by tiles of kTile x kTile pixels: one fit per tile
// (its support the tile grown by rings + support_px), evaluated at each of
// its candidates. A candidate's own window would cost one pass over
// (2 half + 1)^2 pixels per candidate; a boundary's candidates come in
// runs, so the tile shares that pass among them.
constexpr int kTile = 4;

// Exponents of the basis 1, x, y, x^2, x y, y^2 (the first 3: the plane).
constexpr int kEx[6] = {0, 1, 0, 2, 1, 0};
constexpr int kEy[6] = {0, 0, 1, 0, 1, 2};

struct Extended {
  std::size_t p;
  float u, v, su, sv;
};

// Sums over the support of x^a y^b (a + b <= 4), of x^a y^b times the
// coordinates (a + b <= 2), of the variances and of the modulation, in
// coordinates relative to the tile's centre and scaled by 1 / half so that
// the normal matrix is well conditioned.
struct Moments {
  double s[5][5] = {};
  double su[6] = {}, sv[6] = {};
  double var_u = 0, var_v = 0, mod = 0;
  int n = 0;

  void add(double x, double y, double u, double v, double vu, double vv, double m) {
    double px[5] = {1, x, x * x, 0, 0}, py[5] = {1, y, y * y, 0, 0};
    px[3] = px[2] * x, px[4] = px[2] * px[2];
    py[3] = py[2] * y, py[4] = py[2] * py[2];
    for (int a = 0; a <= 4; ++a)
      for (int b = 0; a + b <= 4; ++b) s[a][b] += px[a] * py[b];
    for (int k = 0; k < 6; ++k) {
      const double w = px[kEx[k]] * py[kEy[k]];
      su[k] += w * u;
      sv[k] += w * v;
    }
    var_u += vu, var_v += vv, mod += m;
    ++n;
  }
};

// The fit of N terms (6: quadratic, 3: plane) from the moments.
template <int N>
struct Fit {
  Eigen::LDLT<Eigen::Matrix<double, N, N>> ldlt;
  Eigen::Matrix<double, N, 1> cu, cv;
  bool ok = false;

  explicit Fit(const Moments& m) {
    Eigen::Matrix<double, N, N> M;
    Eigen::Matrix<double, N, 1> bu, bv;
    for (int i = 0; i < N; ++i) {
      for (int j = 0; j < N; ++j) M(i, j) = m.s[kEx[i] + kEx[j]][kEy[i] + kEy[j]];
      bu(i) = m.su[i];
      bv(i) = m.sv[i];
    }
    ldlt.compute(M);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return;
    cu = ldlt.solve(bu);
    cv = ldlt.solve(bv);
    ok = cu.allFinite() && cv.allFinite();
  }

  // Value at (x, y) and the squared noise gain a^T M^-1 a: the value is
  // sum_i (a^T M^-1 a_i) u_i, whose gain sum_i (a^T M^-1 a_i)^2 is that.
  bool at(double x, double y, double max_gain2, double* u, double* v, double* gain2) const {
    if (!ok) return false;
    const double px[3] = {1, x, x * x}, py[3] = {1, y, y * y};
    Eigen::Matrix<double, N, 1> a;
    for (int k = 0; k < N; ++k) a(k) = px[kEx[k]] * py[kEy[k]];
    *gain2 = a.dot(ldlt.solve(a));
    if (!(*gain2 > 0) || !(*gain2 <= max_gain2)) return false;
    *u = cu.dot(a);
    *v = cv.dot(a);
    return true;
  }
};

}  // namespace

std::size_t extend_to_edges(DecodeResult& d, const EdgeExtensionOptions& o) {
  if (o.rings <= 0) return 0;
  const int W = d.u.width, H = d.u.height;
  // Only the tiles that hold an eroded pixel are visited; one pass over
  // the reject bytes finds them (the boundaries are a small part of an
  // image, so nothing else here is proportional to its size).
  const int ntx = (W + kTile - 1) / kTile, nty = (H + kTile - 1) / kTile;
  std::vector<std::uint8_t> tile_has(static_cast<std::size_t>(ntx) * static_cast<std::size_t>(nty), 0);
  for (int y = 0; y < H; ++y) {
    const std::uint8_t* row = &d.reject(0, y);
    for (int x = 0; x < W; ++x)
      if (row[x] == kRejectEroded) tile_has[static_cast<std::size_t>(y / kTile) * static_cast<std::size_t>(ntx) + x / kTile] = 1;
  }
  auto kept = [&](int x, int y) { return d.reject(x, y) == 0; };
  // An eroded pixel within `rings` (Chebyshev) of a kept one.
  auto candidate = [&](int x, int y) {
    if (d.reject(x, y) != kRejectEroded) return false;
    for (int yy = std::max(0, y - o.rings); yy <= std::min(H - 1, y + o.rings); ++yy)
      for (int xx = std::max(0, x - o.rings); xx <= std::min(W - 1, x + o.rings); ++xx)
        if (kept(xx, yy)) return true;
    return false;
  };
  const int half = o.rings + o.support_px;
  const double max_gain2 = o.max_noise_gain * o.max_noise_gain;
  std::vector<Extended> out;
  for (int ty = 0; ty < H; ty += kTile)
    for (int tx = 0; tx < W; tx += kTile) {
      if (!tile_has[static_cast<std::size_t>(ty / kTile) * static_cast<std::size_t>(ntx) + tx / kTile]) continue;
      const int tx1 = std::min(W, tx + kTile), ty1 = std::min(H, ty + kTile);
      bool is_candidate[kTile][kTile] = {};
      bool any = false;
      for (int y = ty; y < ty1; ++y)
        for (int x = tx; x < tx1; ++x) {
          is_candidate[y - ty][x - tx] = candidate(x, y);
          any = any || is_candidate[y - ty][x - tx];
        }
      if (!any) continue;
      // The tile's support, relative to its centre, scaled by 1 / half;
      // coordinates relative to the first support pixel's (float's 24 bits
      // hold the screen's 4 digits and 3 decimals; the squares would not).
      const double cx = 0.5 * (tx + tx1 - 1), cy = 0.5 * (ty + ty1 - 1), scale = 1.0 / half;
      Moments m;
      double u0 = NAN, v0 = NAN;
      for (int y = std::max(0, ty - half); y < std::min(H, ty1 + half); ++y)
        for (int x = std::max(0, tx - half); x < std::min(W, tx1 + half); ++x) {
          if (!kept(x, y)) continue;
          if (std::isnan(u0)) u0 = d.u(x, y), v0 = d.v(x, y);
          const double su = d.sigma_u(x, y), sv = d.sigma_v(x, y);
          m.add((x - cx) * scale, (y - cy) * scale, d.u(x, y) - u0, d.v(x, y) - v0, su * su, sv * sv, d.modulation(x, y));
        }
      if (m.n < o.min_support_plane) continue;
      // A quadratic where the support allows it; in a sliver of data too
      // narrow for one (a die's side close to the rim), a plane.
      const Fit<6> quad(m);
      std::optional<Fit<3>> plane;  // made when a candidate needs it
      const bool use_quad = quad.ok && m.n >= o.min_support;
      const double mean_mod = m.mod / m.n, var_u = m.var_u / m.n, var_v = m.var_v / m.n;
      for (int y = ty; y < ty1; ++y)
        for (int x = tx; x < tx1; ++x) {
          if (!is_candidate[y - ty][x - tx] || !(d.modulation(x, y) >= o.min_modulation_ratio * mean_mod)) continue;
          const double fx = (x - cx) * scale, fy = (y - cy) * scale;
          double u = 0, v = 0, g2 = 0;
          if (!(use_quad && quad.at(fx, fy, max_gain2, &u, &v, &g2))) {
            if (!plane) plane.emplace(m);
            if (!plane->at(fx, fy, max_gain2, &u, &v, &g2)) continue;
          }
          // The fitted value's sigma: the support's mean variance times
          // the gain (the support's sigma is smooth over a window).
          out.push_back({static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x),
                         static_cast<float>(u0 + u), static_cast<float>(v0 + v),
                         static_cast<float>(std::sqrt(g2 * var_u)), static_cast<float>(std::sqrt(g2 * var_v))});
        }
    }
  for (const Extended& e : out) {
    d.u.data[e.p] = e.u;
    d.v.data[e.p] = e.v;
    d.sigma_u.data[e.p] = e.su;
    d.sigma_v.data[e.p] = e.sv;
    d.reject.data[e.p] = kRejectNone;
  }
  d.stats.extended += out.size();
  d.stats.valid += out.size();
  return out.size();
}

}  // namespace pmd
