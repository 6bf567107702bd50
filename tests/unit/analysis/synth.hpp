// Analytic surfaces for the analysis tests: slopes and heights sampled on
// a grid inside a disc, NaN outside.
#pragma once

#include <cmath>
#include <functional>

#include "metrology/core/grid.hpp"

namespace pmd::test {

struct Slopes {
  Map sx, sy;
};

// f(x, y, &zx, &zy) gives the analytic slopes.
inline Slopes slopes_on_disc(const Grid& g, double diameter_mm,
                             const std::function<void(double, double, double*, double*)>& f) {
  Slopes s{Map(g), Map(g)};
  const double r2 = 0.25 * diameter_mm * diameter_mm * (1 + 1e-12);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      if (x * x + y * y > r2) continue;
      double zx, zy;
      f(x, y, &zx, &zy);
      s.sx(i, j) = zx;
      s.sy(i, j) = zy;
    }
  return s;
}

inline Map height_on_disc(const Grid& g, double diameter_mm, const std::function<double(double, double)>& f) {
  Map m(g);
  const double r2 = 0.25 * diameter_mm * diameter_mm * (1 + 1e-12);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      if (x * x + y * y <= r2) m(i, j) = f(x, y);
    }
  return m;
}

// Sphere z = R - sqrt(R^2 - r^2) (vertex at the origin; R > 0 concave up).
inline void sphere_slopes(double R, double x, double y, double* zx, double* zy) {
  const double s = std::sqrt(R * R - x * x - y * y) * (R > 0 ? 1.0 : -1.0);
  *zx = x / s;
  *zy = y / s;
}
inline double sphere_height(double R, double x, double y) {
  return R - std::sqrt(R * R - x * x - y * y) * (R > 0 ? 1.0 : -1.0);
}

}  // namespace pmd::test
