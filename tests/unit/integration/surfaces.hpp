// Analytic test surfaces with exact slopes for the integration tests.
#pragma once

#include <cmath>
#include <algorithm>
#include <functional>
#include <initializer_list>
#include <numbers>

#include "metrology/core/grid.hpp"

namespace pmd::test {

struct Sampled {
  Map z, sx, sy;
};

// z(x, y) and its exact gradient sampled on g.
inline Sampled sample(const Grid& g, const std::function<double(double, double)>& z,
                      const std::function<double(double, double)>& dzdx,
                      const std::function<double(double, double)>& dzdy) {
  Sampled s{Map(g), Map(g), Map(g)};
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      s.z(i, j) = z(g.x(i), g.y(j));
      s.sx(i, j) = dzdx(g.x(i), g.y(j));
      s.sy(i, j) = dzdy(g.x(i), g.y(j));
    }
  return s;
}

// Paper eq. (13) / Huang et al. 2017: z = cos(2 pi x^2 / 3000) cos(2 pi y^2 / 3000)
// on x, y = 1..256 at unit spacing.
inline Sampled chirp_surface() {
  constexpr double k = 2.0 * std::numbers::pi / 3000.0;
  const Grid g{1.0, 1.0, 1.0, 1.0, 256, 256};
  return sample(
      g, [=](double x, double y) { return std::cos(k * x * x) * std::cos(k * y * y); },
      [=](double x, double y) { return -2.0 * k * x * std::sin(k * x * x) * std::cos(k * y * y); },
      [=](double x, double y) { return -2.0 * k * y * std::cos(k * x * x) * std::sin(k * y * y); });
}

// Invalidate a node in all three maps.
inline void drop(Sampled& s, int i, int j) {
  s.z(i, j) = kNaN;
  s.sx(i, j) = kNaN;
  s.sy(i, j) = kNaN;
}

// RMS of (a - b) after removing the mean, over nodes finite in both; also
// returns the number of nodes compared.
inline double rms_after_mean(const Map& a, const Map& b, std::size_t* count = nullptr) {
  double sum = 0.0, sum2 = 0.0;
  std::size_t n = 0;
  for (std::size_t p = 0; p < a.v.size(); ++p) {
    if (!std::isfinite(a.v[p]) || !std::isfinite(b.v[p])) continue;
    const double d = a.v[p] - b.v[p];
    sum += d;
    sum2 += d * d;
    ++n;
  }
  if (count) *count = n;
  if (n == 0) return kNaN;
  const double mean = sum / static_cast<double>(n);
  return std::sqrt(std::max(0.0, sum2 / static_cast<double>(n) - mean * mean));
}

}  // namespace pmd::test

namespace pmd::test {

// A wafer-like mask: disc of radius r (mm) centred on the origin, a V notch
// at -y (depth `notch` mm), and round holes of radius 2 mm at the given
// centres. Samples outside are set to NaN in all maps.
struct Hole {
  double x, y, r;
};
inline void apply_wafer_mask(Sampled& s, double r, double notch, std::initializer_list<Hole> holes) {
  const Grid& g = s.z.grid;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      bool keep = std::hypot(x, y) <= r;
      if (y < -r + notch && std::abs(x) < -r + notch - y) keep = false;  // 90 degree V
      for (const Hole& h : holes)
        if (std::hypot(x - h.x, y - h.y) < h.r) keep = false;
      if (!keep) drop(s, i, j);
    }
}

inline std::size_t count_finite(const Map& m) {
  std::size_t n = 0;
  for (double v : m.v) n += std::isfinite(v);
  return n;
}

}  // namespace pmd::test
