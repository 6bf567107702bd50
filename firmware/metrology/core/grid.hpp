// Uniform grids and maps in the world frame W (DESIGN.md "Maps").
// Column i, row j is the point x = x0 + i*dx, y = y0 + j*dy; row 0 is the
// smallest y. Values are stored row-major (index j*nx + i); NaN = no data.
#pragma once

#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

namespace pmd {

struct Grid {
  double x0_mm = 0.0, y0_mm = 0.0;
  double dx_mm = 1.0, dy_mm = 1.0;
  int nx = 0, ny = 0;

  double x(int i) const { return x0_mm + i * dx_mm; }
  double y(int j) const { return y0_mm + j * dy_mm; }
  std::size_t size() const { return static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny); }
  std::size_t index(int i, int j) const {
    return static_cast<std::size_t>(j) * static_cast<std::size_t>(nx) + static_cast<std::size_t>(i);
  }
  bool operator==(const Grid&) const = default;

  // Nodes per side of centered(), computed in double so that no spacing,
  // however small, overflows; NaN for a non-positive or non-finite input.
  static double centered_side(double diameter_mm, double spacing_mm) {
    if (!(diameter_mm > 0) || !(spacing_mm > 0) || !std::isfinite(diameter_mm) || !std::isfinite(spacing_mm))
      return std::numeric_limits<double>::quiet_NaN();
    return 2.0 * std::ceil(0.5 * diameter_mm / spacing_mm - 1e-9) + 1.0;
  }

  // A square grid of spacing `spacing_mm` centred on the origin that covers a
  // disc of the given diameter (the RC grid of a wafer). An empty grid
  // (0 x 0 nodes) when the side would not fit in an int or the inputs are
  // not positive: callers bound the node count first (validate of
  // ProcessOptions), this only guarantees no overflow.
  static Grid centered(double diameter_mm, double spacing_mm) {
    const double side = centered_side(diameter_mm, spacing_mm);
    if (!(side <= static_cast<double>(std::numeric_limits<int>::max()))) return Grid{0.0, 0.0, 1.0, 1.0, 0, 0};
    const int n = static_cast<int>(side);
    const int half = (n - 1) / 2;
    return Grid{-half * spacing_mm, -half * spacing_mm, spacing_mm, spacing_mm, n, n};
  }
};

// Same grid up to rounding of the float values read back from files.
inline bool same_grid(const Grid& a, const Grid& b, double tol_mm = 1e-6) {
  return a.nx == b.nx && a.ny == b.ny && std::abs(a.x0_mm - b.x0_mm) <= tol_mm &&
         std::abs(a.y0_mm - b.y0_mm) <= tol_mm && std::abs(a.dx_mm - b.dx_mm) <= tol_mm &&
         std::abs(a.dy_mm - b.dy_mm) <= tol_mm;
}

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A scalar field on a Grid, double precision in memory (float32 on disk).
struct Map {
  Grid grid;
  std::vector<double> v;

  Map() = default;
  explicit Map(const Grid& g, double fill = kNaN) : grid(g), v(g.size(), fill) {}

  double& operator()(int i, int j) { return v[grid.index(i, j)]; }
  double operator()(int i, int j) const { return v[grid.index(i, j)]; }
  bool valid(int i, int j) const { return std::isfinite((*this)(i, j)); }
};

// The size of an image, px (a file's header, a picture to draw).
struct ImageSize {
  int width = 0, height = 0;
  bool operator==(const ImageSize&) const = default;
};

// A dense image on the camera pixel grid (column x, row y), row-major.
template <class T>
struct Image {
  int width = 0, height = 0;
  std::vector<T> data;

  Image() = default;
  Image(int w, int h, T fill = T{}) : width(w), height(h), data(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), fill) {}
  T& operator()(int x, int y) { return data[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)]; }
  const T& operator()(int x, int y) const { return data[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x)]; }
  std::size_t size() const { return data.size(); }
};

}  // namespace pmd
