// Simulated ChArUco board images, as board_sim.hpp's checkerboards: the
// camera model's own distortion, the pixel footprint integrated where an
// edge crosses it, a Gaussian lens blur of 1 px, white/black at 220/30
// counts plus 1 count of noise. The markers' cells come from OpenCV's
// dictionary through dataset/charuco.hpp (charuco_markers), so the
// detector sees the board it was told about.
#pragma once

#include <cmath>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Geometry>

#include "board_sim.hpp"
#include "dataset/charuco.hpp"
#include "must.hpp"

namespace pmd::calibtest {

struct CharucoTarget {
  CharucoSpec spec;
  std::vector<CharucoMarker> markers;
  std::vector<int> marker_of_square;  // squares_x * squares_y, -1: no marker
  int white_parity = 0;               // (i + j) & 1 of the white squares
};

inline CharucoTarget charuco_target(const CharucoSpec& b) {
  CharucoTarget t;
  t.spec = b;
  t.markers = test::must(charuco_markers(b), "charuco markers");
  t.marker_of_square.assign(static_cast<std::size_t>(b.squares_x * b.squares_y), -1);
  for (std::size_t k = 0; k < t.markers.size(); ++k) {
    Eigen::Vector2d c(0, 0);
    for (const auto& p : t.markers[k].corners_mm) c += 0.25 * p;
    const int i = static_cast<int>(std::floor(c.x() / b.square_mm)), j = static_cast<int>(std::floor(c.y() / b.square_mm));
    t.marker_of_square[static_cast<std::size_t>(j * b.squares_x + i)] = static_cast<int>(k);
    t.white_parity = (i + j) & 1;  // markers sit in the white squares
  }
  return t;
}

// Luminance of the printed board at board point (x, y) mm: one square of
// white margin around the squares, grey (128) beyond. `in_marker` says
// whether the point lies in a marker (whose edges need less care than
// the squares' corners, which are what the calibration measures).
inline double charuco_value(const CharucoTarget& T, double x, double y, bool& in_marker) {
  in_marker = false;
  const CharucoSpec& b = T.spec;
  const int i = static_cast<int>(std::floor(x / b.square_mm)), j = static_cast<int>(std::floor(y / b.square_mm));
  if (i < -1 || j < -1 || i > b.squares_x || j > b.squares_y) return 128.0;
  if (i == -1 || j == -1 || i == b.squares_x || j == b.squares_y) return 220.0;
  const int k = T.marker_of_square[static_cast<std::size_t>(j * b.squares_x + i)];
  if (k < 0) return ((i + j) & 1) == T.white_parity ? 220.0 : 30.0;
  const CharucoMarker& m = T.markers[static_cast<std::size_t>(k)];
  const Eigen::Vector2d p(x, y), e1 = m.corners_mm[1] - m.corners_mm[0], e2 = m.corners_mm[3] - m.corners_mm[0];
  const double a = (p - m.corners_mm[0]).dot(e1) / e1.squaredNorm(), c = (p - m.corners_mm[0]).dot(e2) / e2.squaredNorm();
  if (!(a >= 0 && a < 1 && c >= 0 && c < 1)) return 220.0;
  in_marker = true;
  const int n = m.cells_per_side;
  const int col = std::min(n - 1, static_cast<int>(a * n)), row = std::min(n - 1, static_cast<int>(c * n));
  return m.cells[static_cast<std::size_t>(row * n + col)] ? 220.0 : 30.0;
}

// The board posed as X_c = R X_b + t (board frame: OpenCV's, x along the
// squares' rows, z into the board, away from the camera).
inline BoardImage render_charuco(const RayMap& m, const CharucoTarget& T, const Eigen::Matrix3d& R,
                                 const Eigen::Vector3d& t, std::uint64_t seed, const std::string& name) {
  BoardImage img;
  img.name = name;
  img.bit_depth = 8;
  img.image = Image<std::uint16_t>(m.width, m.height);
  const Eigen::Vector3d n = R.col(2);
  const double nd = n.dot(t);
  const auto value = [&](const Eigen::Vector2d& xn, bool& in_marker) {
    in_marker = false;
    const Eigen::Vector3d ray(xn.x(), xn.y(), 1.0);
    const double den = n.dot(ray);
    if (std::abs(den) <= 1e-12) return 128.0;
    const Eigen::Vector3d B = R.transpose() * ((nd / den) * ray - t);
    return charuco_value(T, B.x(), B.y(), in_marker);
  };
  std::vector<double> lum(static_cast<std::size_t>(m.width * m.height));
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x) {
      const Eigen::Vector2d &c00 = m.corner(x, y), &c10 = m.corner(x + 1, y), &c01 = m.corner(x, y + 1),
                            &c11 = m.corner(x + 1, y + 1);
      bool mk[5];
      const double v00 = value(c00, mk[0]);
      double& out = lum[static_cast<std::size_t>(y * m.width + x)];
      const bool same = value(c10, mk[1]) == v00 && value(c01, mk[2]) == v00 && value(c11, mk[3]) == v00 &&
                        value(0.25 * (c00 + c10 + c01 + c11), mk[4]) == v00;
      if (same) {
        out = v00;
        continue;
      }
      // Edges of the squares (the measured corners) integrated 16 x 16 as
      // the checkerboards are; edges inside a marker only 4 x 4 (they only
      // have to be found, and there are many of them).
      const bool marker_edge = mk[0] || mk[1] || mk[2] || mk[3] || mk[4];
      const int sub = marker_edge ? 4 : 16;
      double acc = 0;
      bool dummy = false;
      for (int sy = 0; sy < sub; ++sy)
        for (int sx = 0; sx < sub; ++sx) {
          const double a = (sx + 0.5) / sub, bb = (sy + 0.5) / sub;
          acc += value((1 - bb) * ((1 - a) * c00 + a * c10) + bb * ((1 - a) * c01 + a * c11), dummy);
        }
      out = acc / (sub * sub);
    }
  gaussian_blur(lum, m.width, m.height, 1.0);
  sim::Rng rng(seed);
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x) {
      const double v = lum[static_cast<std::size_t>(y * m.width + x)] + 1.0 * rng.normal();
      img.image(x, y) = static_cast<std::uint16_t>(std::clamp(std::lround(v), 0L, 255L));
    }
  return img;
}

// A board larger than the field at the working distance: 12 x 9 squares
// of 30 mm (360 x 270 mm; the field is ~390 x 240 mm at 550 mm), 22 mm
// markers.
inline CharucoSpec standard_charuco() { return {12, 9, 30.0, 22.0, "5x5_100"}; }

// Views that each show part of the board: its centre placed toward each
// of 5 x 3 positions over the image so that the board runs off the image
// there, tilted 20-30 deg toward the image centre and alternately about
// the other axis, 480-640 mm away; plus two whole views, rotated in-plane.
inline std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> charuco_poses_partial(const CameraModel& c,
                                                                                     const CharucoSpec& b) {
  const double w = b.squares_x * b.square_mm, h = b.squares_y * b.square_mm;
  const auto pose = [&](double ax, double ay, double az, const Eigen::Vector3d& centre) {
    const Eigen::Matrix3d R = (Eigen::AngleAxisd(az * M_PI / 180, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(ay * M_PI / 180, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(ax * M_PI / 180, Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    return std::make_pair(R, Eigen::Vector3d(centre - R * Eigen::Vector3d(0.5 * w, 0.5 * h, 0)));
  };
  std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> out;
  int k = 0;
  for (int gy = -1; gy <= 1; ++gy)
    for (int gx = -2; gx <= 2; ++gx, ++k) {
      const double z = 480 + 40 * (k % 5);
      const double ay = -22.0 * gx / 2 + (gx == 0 ? (k % 2 ? 25 : -25) : 0);
      const double ax = 22.0 * gy + (gy == 0 ? (k % 2 ? -20 : 20) : 0);
      const double az = (k % 3 - 1) * 10.0;
      // The board's centre at 60 % (x) and 70 % (y) of the half field
      // toward the grid position: its far side runs off the image there.
      const Eigen::Vector3d centre(0.6 * gx / 2 * z * (0.5 * c.width) / c.K(0, 0),
                                   0.7 * gy * z * (0.5 * c.height) / c.K(1, 1), z);
      out.push_back(pose(ax, ay, az, centre));
    }
  for (double az : {30.0, -60.0}) out.push_back(pose(15, -15, az, Eigen::Vector3d(0, 0, 900)));
  return out;
}

// The ChArUco calibration set of the section 6.1 camera, rendered once
// per test binary on two workers (each view has its own seed).
inline const std::vector<BoardImage>& standard_charuco_images(const CameraModel& c) {
  static const std::vector<BoardImage> images = [&c] {
    const CharucoTarget T = charuco_target(standard_charuco());
    const auto views = charuco_poses_partial(c, T.spec);
    const RayMap map(c);
    std::vector<BoardImage> out(views.size());
    const auto work = [&](std::size_t first) {
      for (std::size_t i = first; i < views.size(); i += 2)
        out[i] = render_charuco(map, T, views[i].first, views[i].second, 100 + i,
                                "charuco_" + std::to_string(i + 1) + ".png");
    };
    std::thread other(work, 1);
    work(0);
    other.join();
    return out;
  }();
  return images;
}

}  // namespace pmd::calibtest
