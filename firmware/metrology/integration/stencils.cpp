#include "metrology/integration/stencils.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstddef>

#include "metrology/core/grid.hpp"

namespace pmd::integration_detail {
namespace {

void trapezoid(std::span<const double> s, double h, std::span<double> g) {
  for (std::size_t k = 0; k + 1 < s.size(); ++k) g[k] = 0.5 * h * (s[k] + s[k + 1]);
}

// Li et al. 2013: the O(h^5) Southwell-form equation on inner intervals;
// the first and last interval of a run keep the trapezoid.
void hfli(std::span<const double> s, double h, std::span<double> g) {
  trapezoid(s, h, g);
  for (std::size_t k = 1; k + 2 < s.size(); ++k)
    g[k] = h * (-s[k - 1] + 13.0 * s[k] + 13.0 * s[k + 1] - s[k + 2]) / 24.0;
}

// Moments of the not-a-knot cubic spline through m >= 4 equally spaced
// samples, scaled by h^2 (mu_k = h^2 s''(x_k)). Interior equations
// mu_{k-1} + 4 mu_k + mu_{k+1} = 6 (s_{k-1} - 2 s_k + s_{k+1}); not-a-knot
// at x_1 (mu_0 - 2 mu_1 + mu_2 = 0) turns the first one into 6 mu_1 = r_1,
// likewise at x_{m-2}; the rest is tridiagonal in mu_2 .. mu_{m-3}.
void not_a_knot_moments(std::span<const double> s, std::vector<double>& mu, std::vector<double>& c) {
  const std::size_t m = s.size();
  assert(m >= 4);
  mu.assign(m, 0.0);
  auto r = [&](std::size_t k) { return 6.0 * (s[k - 1] - 2.0 * s[k] + s[k + 1]); };
  mu[1] = r(1) / 6.0;
  mu[m - 2] = r(m - 2) / 6.0;
  if (m >= 5) {
    // Thomas algorithm on rows 2 .. m-3: diagonal 4, off-diagonals 1.
    const std::size_t first = 2, last = m - 3;
    c.assign(m, 0.0);
    for (std::size_t k = first; k <= last; ++k) {
      double rhs = r(k);
      if (k == first) rhs -= mu[1];
      if (k == last) rhs -= mu[m - 2];
      const double denom = k == first ? 4.0 : 4.0 - c[k - 1];
      mu[k] = (k == first ? rhs : rhs - mu[k - 1]) / denom;
      c[k] = 1.0 / denom;
    }
    for (std::size_t k = last; k > first; --k) mu[k - 1] -= c[k - 1] * mu[k];
  }
  mu[0] = 2.0 * mu[1] - mu[2];
  mu[m - 1] = 2.0 * mu[m - 2] - mu[m - 3];
}

void sli(std::span<const double> s, double h, std::span<double> g, LineWorkspace& ws) {
  if (s.size() < 4) return trapezoid(s, h, g);
  not_a_knot_moments(s, ws.a, ws.b);
  const std::vector<double>& mu = ws.a;
  for (std::size_t k = 0; k + 1 < s.size(); ++k)
    g[k] = h * (0.5 * (s[k] + s[k + 1]) - (mu[k] + mu[k + 1]) / 24.0);
}

// Derivative at 0 of the polynomial interpolating samples at the integer
// offsets pos (pos[0] == 0, all distinct): w[q] = L_q'(0).
void derivative_weights(std::span<const int> pos, std::vector<double>& w) {
  const std::size_t m = pos.size();
  w.assign(m, 0.0);
  for (std::size_t q = 0; q < m; ++q) {
    if (pos[q] == 0) {
      double a = 0.0;
      for (std::size_t r = 0; r < m; ++r)
        if (r != q) a -= 1.0 / pos[r];
      w[q] = a;
      continue;
    }
    double num = 1.0, den = 1.0;
    for (std::size_t r = 0; r < m; ++r) {
      if (r == q) continue;
      if (pos[r] != 0) num *= -pos[r];
      den *= pos[q] - pos[r];
    }
    w[q] = num / den;
  }
}

void run_differences(Integrator method, std::span<const double> s, double h, std::span<double> g,
                     LineWorkspace& ws) {
  switch (method) {
    case Integrator::kTfli: return trapezoid(s, h, g);
    case Integrator::kHfli: return hfli(s, h, g);
    case Integrator::kSli: return sli(s, h, g, ws);
    case Integrator::kSlih: return;  // handled per line
  }
}

const DerivativeStencil& stencil_for(std::uint32_t pattern, LineWorkspace& ws) {
  if (pattern == kSlihFullPattern) return ws.centred;
  auto it = ws.stencils.find(pattern);
  if (it == ws.stencils.end()) it = ws.stencils.emplace(pattern, slih_stencil(pattern)).first;
  return it->second;
}

// d at node p from stencil st along a line with sample stride `stride`.
double apply(const DerivativeStencil& st, const double* s, std::ptrdiff_t stride) {
  double acc = 0.0;
  for (int q = 0; q < st.n; ++q) acc += st.w[static_cast<std::size_t>(q)] * s[st.offset[static_cast<std::size_t>(q)] * stride];
  return acc;
}

// The centred stencil is antisymmetric: sum_r c_r (s[+r] - s[-r]).
double apply_centred(const std::array<double, kSlihReach + 1>& c, const double* s, std::ptrdiff_t stride) {
  double acc = 0.0;
  for (int r = 1; r <= (kSlihMaxPoints - 1) / 2; ++r)
    acc += c[static_cast<std::size_t>(r)] * (s[r * stride] - s[-r * stride]);
  return acc;
}

std::array<double, kSlihReach + 1> centred_coefficients(const DerivativeStencil& st) {
  std::array<double, kSlihReach + 1> c{};
  for (int q = 0; q < st.n; ++q)
    if (st.offset[static_cast<std::size_t>(q)] > 0)
      c[static_cast<std::size_t>(st.offset[static_cast<std::size_t>(q)])] = st.w[static_cast<std::size_t>(q)];
  return c;
}

}  // namespace

DerivativeStencil slih_stencil(std::uint32_t pattern) {
  constexpr int R = kSlihReach;
  std::vector<int> pos{0};
  auto has = [&](int r) { return (pattern >> (r + R)) & 1u; };
  for (int r = 1; r <= R && pos.size() < kSlihMaxPoints; ++r) {
    if (has(-r)) pos.push_back(-r);
    if (pos.size() < kSlihMaxPoints && has(r)) pos.push_back(r);
  }
  std::vector<double> w;
  for (;;) {
    derivative_weights(pos, w);
    double g2 = 0.0;
    for (double x : w) g2 += x * x;
    if (std::sqrt(g2) <= kSlihMaxGain || pos.size() <= 2) break;
    pos.pop_back();  // farthest sample
  }
  DerivativeStencil st;
  if (pos.size() < 2) return st;  // isolated sample: derivative 0, unused
  st.n = static_cast<int>(pos.size());
  for (std::size_t q = 0; q < pos.size(); ++q) {
    st.offset[q] = pos[q];
    st.w[q] = w[q];
  }
  return st;
}

void slih_derivatives(std::span<const double> s, std::span<const std::uint8_t> valid, int nx, int ny, bool along_y,
                      std::span<double> d, LineWorkspace& ws) {
  constexpr int R = kSlihReach;
  constexpr std::uint32_t kTop = 1u << (2 * R);
  assert(s.size() == valid.size() && d.size() == s.size());
  assert(s.size() == static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny));
  const std::array<double, R + 1> c = centred_coefficients(ws.centred);
  const std::size_t unx = static_cast<std::size_t>(nx);
  auto ok = [&](int i, int j) { return i >= 0 && i < nx && j >= 0 && j < ny && valid[static_cast<std::size_t>(j) * unx + static_cast<std::size_t>(i)]; };
  if (!along_y) {
    for (int j = 0; j < ny; ++j) {
      const std::size_t row = static_cast<std::size_t>(j) * unx;
      std::uint32_t pattern = 0;
      for (int r = -R; r <= R; ++r)
        if (ok(r, j)) pattern |= 1u << (r + R);
      for (int i = 0; i < nx; ++i) {
        if (i > 0) pattern = (pattern >> 1) | (ok(i + R, j) ? kTop : 0u);
        const std::size_t p = row + static_cast<std::size_t>(i);
        if (!valid[p]) {
          d[p] = 0.0;
          continue;
        }
        d[p] = pattern == kSlihFullPattern ? apply_centred(c, &s[p], 1) : apply(stencil_for(pattern, ws), &s[p], 1);
      }
    }
    return;
  }
  // Along y: walk the rows in memory order, one sliding pattern per column.
  std::vector<std::uint32_t>& pat = ws.patterns;
  pat.assign(unx, 0u);
  for (int i = 0; i < nx; ++i)
    for (int r = -R; r <= R; ++r)
      if (ok(i, r)) pat[static_cast<std::size_t>(i)] |= 1u << (r + R);
  const auto stride = static_cast<std::ptrdiff_t>(nx);
  for (int j = 0; j < ny; ++j) {
    const std::size_t row = static_cast<std::size_t>(j) * unx;
    if (j > 0)
      for (int i = 0; i < nx; ++i)
        pat[static_cast<std::size_t>(i)] = (pat[static_cast<std::size_t>(i)] >> 1) | (ok(i, j + R) ? kTop : 0u);
    for (int i = 0; i < nx; ++i) {
      const std::size_t p = row + static_cast<std::size_t>(i);
      if (!valid[p]) {
        d[p] = 0.0;
        continue;
      }
      const std::uint32_t pattern = pat[static_cast<std::size_t>(i)];
      d[p] = pattern == kSlihFullPattern ? apply_centred(c, &s[p], stride) : apply(stencil_for(pattern, ws), &s[p], stride);
    }
  }
}

void line_differences(Integrator method, std::span<const double> s, std::span<const std::uint8_t> valid, double h,
                      std::span<double> g, LineWorkspace& ws) {
  assert(valid.size() == s.size() && g.size() + 1 == s.size());
  std::fill(g.begin(), g.end(), kNaN);
  const std::size_t n = s.size();
  if (method == Integrator::kSlih) {
    ws.d.resize(n);
    slih_derivatives(s, valid, static_cast<int>(n), 1, false, ws.d, ws);
    for (std::size_t k = 0; k + 1 < n; ++k)
      if (valid[k] && valid[k + 1]) g[k] = h * (0.5 * (s[k] + s[k + 1]) + (ws.d[k] - ws.d[k + 1]) / 12.0);
    return;
  }
  for (std::size_t i = 0; i < n;) {
    if (!valid[i]) {
      ++i;
      continue;
    }
    std::size_t end = i;
    while (end < n && valid[end]) ++end;
    if (end - i >= 2) run_differences(method, s.subspan(i, end - i), h, g.subspan(i, end - i - 1), ws);
    i = end;
  }
}

}  // namespace pmd::integration_detail
