#include "metrology/analysis/curvature.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <string>
#include <vector>

namespace pmd {

namespace {

Status check_slope_map(const Map& m, const char* field) {
  if (m.grid.nx <= 0 || m.grid.ny <= 0) return invalid(field, "map is empty");
  if (m.v.size() != m.grid.size())
    return invalid(field, "holds " + std::to_string(m.v.size()) + " values for a " + std::to_string(m.grid.nx) +
                              " x " + std::to_string(m.grid.ny) + " grid");
  if (!(m.grid.dx_mm > 0.0) || !(m.grid.dy_mm > 0.0) || !std::isfinite(m.grid.dx_mm) ||
      !std::isfinite(m.grid.dy_mm))
    return invalid(std::string(field) + ".grid", "spacing dx, dy must be finite and > 0");
  return Status::Ok();
}

// Pass 1 of the curvature fit for one grid row: per node, sums over
// di in [-h, h] of the valid samples of the row: count, di, di^2, s, di*s
// for both slopes. Offsets are local integers, so nothing cancels. With
// sigmas: also the sums of sigma_x^2 and sigma_y^2 (a node without a sigma
// counts as 0, not expected where the slopes are valid). Stored by sum,
// then node (out[c * nx + i]), so that both passes run along a row of
// nodes and vectorise.
enum { kC0, kC1, kC2, kX0, kX1, kY0, kY1, kPx, kPy, kRowSums };
struct RowInputs {
  const Map& sx;
  const Map& sy;
  const Map* sx_sigma;  // both or neither
  const Map* sy_sigma;
  const std::vector<unsigned char>& valid;
  int h;
};
// A row's samples, 0 where not valid (w: 1 where valid).
struct RowSamples {
  std::vector<double> w, sx, sy, px, py;
  explicit RowSamples(int nx)
      : w(static_cast<std::size_t>(nx)), sx(w.size()), sy(w.size()), px(w.size()), py(w.size()) {}
};
// For i in [lo, hi): s0[i] += x, then s1[i] += d x and s2[i] += d d x
// for the first Terms of them, with x = r[i + offset]: pass 1 weighs a
// sample by its offset along the row (d = offset), pass 2 a row by its
// offset v (offset 0, d = v). Each sum its own restrict pointer: the loop
// vectorises (GCC 12 does not with the sums as parts of one block).
template <int Terms>
PMD_INLINE void add_terms(const double* __restrict r, int offset, double d, int lo, int hi, double* __restrict s0,
                          double* __restrict s1, double* __restrict s2) {
  for (int i = lo; i < hi; ++i) {
    const double x = r[i + offset];
    s0[i] += x;
    if constexpr (Terms >= 2) s1[i] += d * x;
    if constexpr (Terms >= 3) s2[i] += d * d * x;
  }
}

// Pass 1's sums of a row (row_sums), from its samples.
PMD_INLINE void accumulate_row_impl(const RowSamples& r, int h, int nx, bool with_sigma, double* out) {
  const std::size_t stride = static_cast<std::size_t>(nx);
  std::fill(out, out + kRowSums * stride, 0.0);
  auto sum = [&](int which) { return out + static_cast<std::size_t>(which) * stride; };
  for (int di = -h; di <= h; ++di) {
    // The nodes i whose sample i + di is in the row.
    const int lo = std::max(0, -di), hi = std::min(nx, nx - di);
    const double d = di;
    add_terms<3>(r.w.data(), di, d, lo, hi, sum(kC0), sum(kC1), sum(kC2));
    add_terms<2>(r.sx.data(), di, d, lo, hi, sum(kX0), sum(kX1), nullptr);
    add_terms<2>(r.sy.data(), di, d, lo, hi, sum(kY0), sum(kY1), nullptr);
    if (with_sigma) {
      add_terms<1>(r.px.data(), di, d, lo, hi, sum(kPx), nullptr, nullptr);
      add_terms<1>(r.py.data(), di, d, lo, hi, sum(kPy), nullptr, nullptr);
    }
  }
}

// Pass 2: the row sums r of the row v = jj - j away into the column sums
// (by sum, then node, as the row sums); each column sum adds its rows in
// the order of v, as it did node by node.
enum { kN, kU, kV, kUU, kUV, kVV, kSx, kSxu, kSxv, kSy, kSyu, kSyv, kPxx, kPyy, kColSums };
PMD_INLINE void accumulate_column_impl(const double* r, double v, int nx, bool with_sigma, double* col) {
  const std::size_t stride = static_cast<std::size_t>(nx);
  auto row = [&](int which) { return r + static_cast<std::size_t>(which) * stride; };
  auto col_sum = [&](int which) { return col + static_cast<std::size_t>(which) * stride; };
  add_terms<3>(row(kC0), 0, v, 0, nx, col_sum(kN), col_sum(kV), col_sum(kVV));
  add_terms<2>(row(kC1), 0, v, 0, nx, col_sum(kU), col_sum(kUV), nullptr);
  add_terms<1>(row(kC2), 0, v, 0, nx, col_sum(kUU), nullptr, nullptr);
  add_terms<2>(row(kX0), 0, v, 0, nx, col_sum(kSx), col_sum(kSxv), nullptr);
  add_terms<1>(row(kX1), 0, v, 0, nx, col_sum(kSxu), nullptr, nullptr);
  add_terms<2>(row(kY0), 0, v, 0, nx, col_sum(kSy), col_sum(kSyv), nullptr);
  add_terms<1>(row(kY1), 0, v, 0, nx, col_sum(kSyu), nullptr, nullptr);
  if (with_sigma) {
    add_terms<1>(row(kPx), 0, v, 0, nx, col_sum(kPxx), nullptr, nullptr);
    add_terms<1>(row(kPy), 0, v, 0, nx, col_sum(kPyy), nullptr, nullptr);
  }
}

// Each built for each instruction set (metrology/core/isa.hpp): the sums'
// loops at its width, the same bits.
void accumulate_row_baseline(const RowSamples& r, int h, int nx, bool with_sigma, double* out) {
  accumulate_row_impl(r, h, nx, with_sigma, out);
}
void accumulate_column_baseline(const double* r, double v, int nx, bool with_sigma, double* col) {
  accumulate_column_impl(r, v, nx, with_sigma, col);
}
#if PMD_ISA_X86
PMD_TARGET_AVX2 void accumulate_row_avx2(const RowSamples& r, int h, int nx, bool with_sigma, double* out) {
  accumulate_row_impl(r, h, nx, with_sigma, out);
}
PMD_TARGET_AVX2 void accumulate_column_avx2(const double* r, double v, int nx, bool with_sigma, double* col) {
  accumulate_column_impl(r, v, nx, with_sigma, col);
}
PMD_TARGET_AVX512 void accumulate_row_avx512(const RowSamples& r, int h, int nx, bool with_sigma, double* out) {
  accumulate_row_impl(r, h, nx, with_sigma, out);
}
PMD_TARGET_AVX512 void accumulate_column_avx512(const double* r, double v, int nx, bool with_sigma, double* col) {
  accumulate_column_impl(r, v, nx, with_sigma, col);
}
#endif

void accumulate_row(const RowSamples& r, int h, int nx, bool with_sigma, double* out, cpu::Isa isa) {
  PMD_DISPATCH(isa, accumulate_row, r, h, nx, with_sigma, out);
}

void accumulate_column(const double* r, double v, int nx, bool with_sigma, double* col, cpu::Isa isa) {
  PMD_DISPATCH(isa, accumulate_column, r, v, nx, with_sigma, col);
}

// The offsets d run outside the nodes, from -h up, so that each node
// adds its terms in the order of its samples, as a loop over the window
// per node would; a sample that is not valid adds 0 (or -0 from d * 0),
// which leaves a sum as it is: a sum from +0 is never -0. So the sums are
// those of skipping it, bit for bit.
void row_sums(const RowInputs& in, int j, RowSamples& r, double* out, cpu::Isa isa) {
  const Grid& g = in.sx.grid;
  const int nx = g.nx, h = in.h;
  const bool with_sigma = in.sx_sigma != nullptr;
  const std::size_t base = g.index(0, j);
  for (int i = 0; i < nx; ++i) {
    const std::size_t k = base + static_cast<std::size_t>(i);
    const bool ok = in.valid[k] != 0;
    const std::size_t n = static_cast<std::size_t>(i);
    r.w[n] = ok ? 1.0 : 0.0;
    r.sx[n] = ok ? in.sx.v[k] : 0.0;
    r.sy[n] = ok ? in.sy.v[k] : 0.0;
    const double sigx = with_sigma ? in.sx_sigma->v[k] : 0.0, sigy = with_sigma ? in.sy_sigma->v[k] : 0.0;
    r.px[n] = ok && std::isfinite(sigx) ? sigx * sigx : 0.0;
    r.py[n] = ok && std::isfinite(sigy) ? sigy * sigy : 0.0;
  }
  accumulate_row(r, h, nx, with_sigma, out, isa);
}

}  // namespace

Status validate(const CurvatureOptions& options) {
  if (options.window < 3 || options.window % 2 == 0)
    return invalid("window", "must be odd and >= 3 (got " + std::to_string(options.window) + ")");
  if (options.window > 101) return invalid("window", "must be <= 101 (got " + std::to_string(options.window) + ")");
  if (options.min_samples != 0 &&
      (options.min_samples < 3 || options.min_samples > options.window * options.window))
    return invalid("min_samples", "must be 0 (automatic) or between 3 and window^2 = " +
                                      std::to_string(options.window * options.window) + " (got " +
                                      std::to_string(options.min_samples) + ")");
  return Status::Ok();
}

Expected<int> curvature_window_for(double resolution_mm, double grid_mm, double max_mm, const std::string& field) {
  auto mm = [](double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g mm", v);
    return std::string(buf);
  };
  if (!(grid_mm > 0)) return invalid("grid_mm", "must be > 0");
  if (!(resolution_mm >= 2 * grid_mm))
    return invalid(field, "must be at least two grid nodes (" + mm(2 * grid_mm) + " on this grid), got " + mm(resolution_mm));
  if (!(resolution_mm <= max_mm)) return invalid(field, "must be at most the wafer radius, " + mm(max_mm) + ", got " + mm(resolution_mm));
  // The odd node count nearest n = resolution / grid; a tie goes to the
  // smaller (never smoother than asked): 5 mm on 0.5 mm is 9 nodes.
  const double n = resolution_mm / grid_mm;
  const double lo = 2 * std::floor((n + 1e-9 - 1) / 2) + 1;
  const int window = std::max(3, static_cast<int>(n - lo > 1 + 1e-9 ? lo + 2 : lo));
  if (window > 101) return invalid(field, mm(resolution_mm) + " needs " + std::to_string(window) + " nodes per side on this grid; at most 101 (" + mm(101 * grid_mm) + ")");
  return window;
}

PointCurvature curvature_at(double zx, double zy, double zxx, double zxy, double zyy) {
  const double E = 1.0 + zx * zx;
  const double F = zx * zy;
  const double G = 1.0 + zy * zy;
  const double W = std::sqrt(1.0 + zx * zx + zy * zy);
  const double L = zxx / W;
  const double M = zxy / W;
  const double N = zyy / W;
  const double det1 = E * G - F * F;  // = W^2 > 0
  PointCurvature c{};
  c.kx = L / E;
  c.ky = N / G;
  c.mean = (E * N + G * L - 2.0 * F * M) / (2.0 * det1);
  c.gaussian = (L * N - M * M) / det1;
  const double disc = std::sqrt(std::max(0.0, c.mean * c.mean - c.gaussian));
  c.k1 = c.mean + disc;
  c.k2 = c.mean - disc;
  // Geodesic torsion of the x direction: II(e1, e2) in the orthonormal
  // tangent frame e1 = r_x/|r_x|, e2 perpendicular to it. Zero at an
  // umbilic (sphere), z_xy for small slopes.
  c.twist = (E * M - F * L) / (E * std::sqrt(det1));
  return c;
}

CurvatureNoiseGain curvature_noise_gain(const Grid& grid, const CurvatureOptions& options) {
  const double h = options.window / 2;
  const double moment = options.window * h * (h + 1) * (2 * h + 1) / 3.0;  // sum of u^2 over the window
  CurvatureNoiseGain g{};
  g.kx_per_mm = 1.0 / (grid.dx_mm * std::sqrt(moment));
  g.ky_per_mm = 1.0 / (grid.dy_mm * std::sqrt(moment));
  g.mean_per_mm = 0.5 * std::hypot(g.kx_per_mm, g.ky_per_mm);
  return g;
}

Expected<CurvatureMaps> curvature_from_slopes(const Map& sx, const Map& sy, const CurvatureOptions& options,
                                              const Map* sx_sigma, const Map* sy_sigma) {
  return curvature_from_slopes(sx, sy, options, sx_sigma, sy_sigma, cpu::widest());
}

Expected<CurvatureMaps> curvature_from_slopes(const Map& sx, const Map& sy, const CurvatureOptions& options,
                                              const Map* sx_sigma, const Map* sy_sigma, cpu::Isa isa) {
  if (Status s = check_slope_map(sx, "sx"); !s) return s.error();
  if (Status s = check_slope_map(sy, "sy"); !s) return s.error();
  if (!same_grid(sx.grid, sy.grid)) return invalid("sy", "is not on the grid of sx");
  if (Status s = validate(options); !s) return s.error();
  const bool with_sigma = sx_sigma && sy_sigma;
  if (with_sigma && (!same_grid(sx_sigma->grid, sx.grid) || sx_sigma->v.size() != sx.v.size()))
    return invalid("sx_sigma", "is not on the grid of sx");
  if (with_sigma && (!same_grid(sy_sigma->grid, sx.grid) || sy_sigma->v.size() != sx.v.size()))
    return invalid("sy_sigma", "is not on the grid of sx");

  const Grid& g = sx.grid;
  const int nx = g.nx, ny = g.ny;
  const int h = options.window / 2;
  // Automatic rule: a one-sided fit is kept down to the quadrant of a
  // convex corner. The variance of a fitted gradient along u (v) is the
  // sample variance over the centred second moment of the valid offsets
  // along u (v); a fit is kept when both moments are at least those of a
  // (h+1) x (h+1) quadrant, (h+1)^2 h (h+2) / 12: at most sqrt(50/6) = 2.9x
  // the noise of the full window for window 5, 2.2x for a half window at a
  // straight boundary. An explicit min_samples counts samples instead.
  const bool by_count = options.min_samples > 0;
  const int min_samples = by_count ? options.min_samples : 3;
  const double min_moment = (h + 1.0) * (h + 1.0) * h * (h + 2.0) / 12.0 * (1.0 - 1e-9);
  const std::size_t n = g.size();

  // Pass 1 (along x), row by row as pass 2 reaches it: per node, sums
  // over the row's window (row_sums). Only pass 2's window of rows is
  // held, in a ring of 2h + 1 rows (0.23 MB at 300 mm / 0.5 mm, window 5)
  // instead of a map of ten sums per node (26 MB).
  std::vector<unsigned char> valid(n);
  for (std::size_t k = 0; k < n; ++k) valid[k] = std::isfinite(sx.v[k]) && std::isfinite(sy.v[k]);
  const RowInputs in{sx, sy, with_sigma ? sx_sigma : nullptr, with_sigma ? sy_sigma : nullptr, valid, h};
  const int ring = std::min(ny, 2 * h + 1);
  const std::size_t stride = static_cast<std::size_t>(nx);
  std::vector<double> rows(static_cast<std::size_t>(ring) * stride * kRowSums);
  auto ring_row = [&](int jj) { return &rows[static_cast<std::size_t>(jj % ring) * stride * kRowSums]; };
  RowSamples samples(nx);
  int rows_summed = 0;

  CurvatureMaps out;
  for (Map* m : {&out.kx, &out.ky, &out.mean, &out.gaussian, &out.k1, &out.k2, &out.twist}) *m = Map(g);
  if (with_sigma) out.u = {Map(g), Map(g), Map(g)};

  // Pass 2 (along y) and the 3x3 solves. Model per slope map, in index
  // offsets (u, v) from the node: s = a + b u + c v.
  std::vector<double> col(stride * kColSums);
  std::size_t produced = 0;
  for (int j = 0; j < ny; ++j) {
    std::fill(col.begin(), col.end(), 0.0);
    const int lo = std::max(0, j - h), hi = std::min(ny - 1, j + h);
    for (; rows_summed <= hi; ++rows_summed) row_sums(in, rows_summed, samples, ring_row(rows_summed), isa);
    for (int jj = lo; jj <= hi; ++jj) accumulate_column(ring_row(jj), jj - j, nx, with_sigma, col.data(), isa);
    for (int i = 0; i < nx; ++i) {
      const std::size_t k = g.index(i, j);
      if (!valid[k]) continue;
      double c[kColSums];
      for (int which = 0; which < kColSums; ++which) c[which] = col[static_cast<std::size_t>(which) * stride + static_cast<std::size_t>(i)];
      if (c[kN] < min_samples) continue;
      // Normal matrix [[n, U, V], [U, UU, UV], [V, UV, VV]] by cofactors.
      const double a00 = c[kN], a01 = c[kU], a02 = c[kV], a11 = c[kUU], a12 = c[kUV], a22 = c[kVV];
      const double c00 = a11 * a22 - a12 * a12;
      const double c01 = a02 * a12 - a01 * a22;
      const double c02 = a01 * a12 - a02 * a11;
      const double c11 = a00 * a22 - a02 * a02;
      const double c12 = a01 * a02 - a00 * a12;
      const double c22 = a00 * a11 - a01 * a01;
      const double det = a00 * c00 + a01 * c01 + a02 * c02;
      // The samples must span both axes: the centred second moments of u
      // and v must not vanish (det = n * det(centred covariance)).
      if (!(det > 1e-9 * a00 * std::max(1.0, a11) * std::max(1.0, a22))) continue;
      // c11 / det and c22 / det: the gradient variances per unit sample
      // variance, the inverses of the centred moments.
      if (!by_count && (c11 * min_moment > det || c22 * min_moment > det)) continue;
      const double inv = 1.0 / det;
      auto solve = [&](double b0, double b1, double b2, double* x0, double* x1, double* x2) {
        *x0 = (c00 * b0 + c01 * b1 + c02 * b2) * inv;
        *x1 = (c01 * b0 + c11 * b1 + c12 * b2) * inv;
        *x2 = (c02 * b0 + c12 * b1 + c22 * b2) * inv;
      };
      double zx, dsx_du, dsx_dv, zy, dsy_du, dsy_dv;
      solve(c[kSx], c[kSxu], c[kSxv], &zx, &dsx_du, &dsx_dv);
      solve(c[kSy], c[kSyu], c[kSyv], &zy, &dsy_du, &dsy_dv);
      const double zxx = dsx_du / g.dx_mm;
      const double zyy = dsy_dv / g.dy_mm;
      // Mixed derivative seen by both slope maps; average the two.
      const double zxy = 0.5 * (dsx_dv / g.dy_mm + dsy_du / g.dx_mm);
      const PointCurvature p = curvature_at(zx, zy, zxx, zxy, zyy);
      out.kx.v[k] = p.kx;
      out.ky.v[k] = p.ky;
      out.mean.v[k] = p.mean;
      out.gaussian.v[k] = p.gaussian;
      out.k1.v[k] = p.k1;
      out.k2.v[k] = p.k2;
      out.twist.v[k] = p.twist;
      if (with_sigma) {
        // The fitted gradients' variances: the window's mean sample
        // variance times c11 / det (along u) and c22 / det (along v).
        const double var_kx = (c[kPxx] / a00) * (c11 * inv) / (g.dx_mm * g.dx_mm);
        const double var_ky = (c[kPyy] / a00) * (c22 * inv) / (g.dy_mm * g.dy_mm);
        out.u.kx.v[k] = std::sqrt(var_kx);
        out.u.ky.v[k] = std::sqrt(var_ky);
        out.u.mean.v[k] = 0.5 * std::sqrt(var_kx + var_ky);
      }
      ++produced;
    }
  }
  if (produced == 0)
    return Error{ErrorCode::kDegenerate, "sx",
                 "no node has enough valid slope samples in its window for a curvature"};
  return out;
}

}  // namespace pmd
