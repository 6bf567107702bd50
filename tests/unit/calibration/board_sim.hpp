// Simulated checkerboard images for the camera-intrinsics tests: the
// camera model's own distortion, 2x2 supersampling per pixel (a box
// filter), white/black at 220/30 counts plus Gaussian noise.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "metrology/calibration/camera_intrinsics.hpp"
#include "metrology/geometry/camera.hpp"
#include "sim/rng.hpp"

namespace pmd::calibtest {

// Undistorted normalised coordinates of the 2x2 sub-pixel samples of
// every pixel (computed once per camera).
struct RayMap {
  int width = 0, height = 0;
  std::vector<Eigen::Vector2d> xn;  // 4 per pixel
  explicit RayMap(const CameraModel& c) : width(c.width), height(c.height), xn(static_cast<std::size_t>(4 * c.width * c.height)) {
    std::size_t k = 0;
    for (int y = 0; y < height; ++y)
      for (int x = 0; x < width; ++x)
        for (int s = 0; s < 4; ++s) {
          const Eigen::Vector3d r = pixel_ray_camera(c, Eigen::Vector2d(x - 0.25 + 0.5 * (s & 1), y - 0.25 + 0.5 * (s >> 1)));
          xn[k++] = r.head<2>() / r.z();
        }
  }
};

// The board (cols x rows inner corners, `square_mm`) with its first inner
// corner at the board origin, posed as X_c = R X_b + t. One square of
// white margin around the pattern; grey (128) beyond.
inline BoardImage render_board(const RayMap& m, const CheckerboardSpec& b, const Eigen::Matrix3d& R,
                               const Eigen::Vector3d& t, std::uint64_t seed, const std::string& name) {
  BoardImage img;
  img.name = name;
  img.bit_depth = 8;
  img.image = Image<std::uint16_t>(m.width, m.height);
  const Eigen::Vector3d n = R.col(2);
  const double nd = n.dot(t);
  sim::Rng rng(seed);
  const double sq = b.square_mm;
  std::size_t k = 0;
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x) {
      double acc = 0;
      for (int s = 0; s < 4; ++s, ++k) {
        const Eigen::Vector3d ray(m.xn[k].x(), m.xn[k].y(), 1.0);
        const double den = n.dot(ray);
        double val = 128;
        if (std::abs(den) > 1e-12) {
          const Eigen::Vector3d X = (nd / den) * ray;
          const Eigen::Vector3d B = R.transpose() * (X - t);
          const double i = std::floor(B.x() / sq), j = std::floor(B.y() / sq);  // square (i, j): corners at i, i+1
          if (i >= -2 && i <= b.cols && j >= -2 && j <= b.rows) {
            const bool margin = i == -2 || j == -2 || i == b.cols || j == b.rows;
            val = margin ? 220 : ((static_cast<long>(i + j) & 1) ? 220 : 30);
          }
        }
        acc += val;
      }
      const double v = 0.25 * acc + 1.0 * rng.normal();
      img.image(x, y) = static_cast<std::uint16_t>(std::clamp(std::lround(v), 0L, 255L));
    }
  return img;
}

// Board poses spread over the field and tilted up to ~35 deg, 500-800 mm away.
inline std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> board_poses(const CheckerboardSpec& b) {
  const double w = (b.cols - 1) * b.square_mm, h = (b.rows - 1) * b.square_mm;
  struct P {
    double ax, ay, az, x, y, z;
  };
  const std::vector<P> ps = {{0, 0, 0, 0, 0, 650},        {25, 0, 5, -70, -30, 600},   {-25, 10, -5, 70, 30, 620},
                             {0, 30, 10, 60, -40, 700},    {10, -30, 0, -60, 40, 680},  {30, 20, 15, -30, 30, 700},
                             {-30, -20, -10, 30, -30, 700}, {20, -25, 30, 70, 15, 760}, {-15, 30, -30, -70, -15, 740},
                             {35, 0, 90, 0, 0, 800}};
  std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> out;
  for (const P& p : ps) {
    const Eigen::Matrix3d R = (Eigen::AngleAxisd(p.az * M_PI / 180, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(p.ay * M_PI / 180, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(p.ax * M_PI / 180, Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    // Board centre at (x, y, z).
    const Eigen::Vector3d t = Eigen::Vector3d(p.x, p.y, p.z) - R * Eigen::Vector3d(0.5 * w, 0.5 * h, 0);
    out.emplace_back(R, t);
  }
  return out;
}

// Every corner of the board inside the image with `margin_px` to spare?
inline bool board_visible(const CameraModel& c, const CheckerboardSpec& b, const Eigen::Matrix3d& R,
                          const Eigen::Vector3d& t, double margin_px = 20) {
  for (int j = -1; j <= b.rows; ++j)
    for (int i = -1; i <= b.cols; ++i) {
      const Eigen::Vector2d p = project_camera(c, R * Eigen::Vector3d(i * b.square_mm, j * b.square_mm, 0) + t);
      if (!(p.x() > margin_px && p.y() > margin_px && p.x() < c.width - 1 - margin_px && p.y() < c.height - 1 - margin_px))
        return false;
    }
  return true;
}

}  // namespace pmd::calibtest
