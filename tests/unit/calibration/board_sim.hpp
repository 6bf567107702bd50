// Simulated checkerboard images for the camera-intrinsics tests: the
// camera model's own distortion, 4x4 supersampling per pixel (the exact
// pixel footprint, bilinear between the traced rays of its corners), a
// Gaussian lens blur of 0.7 px, white/black at 220/30 counts plus Gaussian
// noise of 1 count. (2x2 box sampling quantises an edge's position to a
// quarter pixel and biases every corner by ~0.1 px: the fit's RMS was
// 0.12 px and the principal point 1.6 px off.)
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <thread>
#include <vector>

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include "metrology/calibration/camera_intrinsics.hpp"
#include "metrology/geometry/camera.hpp"
#include "sim/rng.hpp"

namespace pmd::calibtest {

// Undistorted normalised coordinates of every pixel corner (x - 0.5,
// y - 0.5), (width + 1) x (height + 1), computed once per camera.
struct RayMap {
  int width = 0, height = 0;
  std::vector<Eigen::Vector2d> xn;
  explicit RayMap(const CameraModel& c)
      : width(c.width), height(c.height), xn(static_cast<std::size_t>((c.width + 1) * (c.height + 1))) {
    std::size_t k = 0;
    for (int y = 0; y <= height; ++y)
      for (int x = 0; x <= width; ++x) {
        const Eigen::Vector3d r = pixel_ray_camera(c, Eigen::Vector2d(x - 0.5, y - 0.5));
        xn[k++] = r.head<2>() / r.z();
      }
  }
  const Eigen::Vector2d& corner(int x, int y) const { return xn[static_cast<std::size_t>(y * (width + 1) + x)]; }
};

// Separable Gaussian blur of a float image, clamped at the borders.
inline void gaussian_blur(std::vector<double>& img, int w, int h, double sigma) {
  const int r = static_cast<int>(std::ceil(3 * sigma));
  std::vector<double> k(static_cast<std::size_t>(2 * r + 1));
  double sum = 0;
  for (int i = -r; i <= r; ++i) sum += k[static_cast<std::size_t>(i + r)] = std::exp(-0.5 * i * i / (sigma * sigma));
  for (double& v : k) v /= sum;
  std::vector<double> tmp(img.size());
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      double a = 0;
      for (int i = -r; i <= r; ++i) a += k[static_cast<std::size_t>(i + r)] * img[static_cast<std::size_t>(y * w + std::clamp(x + i, 0, w - 1))];
      tmp[static_cast<std::size_t>(y * w + x)] = a;
    }
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      double a = 0;
      for (int i = -r; i <= r; ++i) a += k[static_cast<std::size_t>(i + r)] * tmp[static_cast<std::size_t>(std::clamp(y + i, 0, h - 1) * w + x)];
      img[static_cast<std::size_t>(y * w + x)] = a;
    }
}

// The board (cols x rows inner corners, `square_mm`) with its first inner
// corner at the board origin, posed as X_c = R X_b + t. One square of
// white margin around the pattern; grey (128) beyond.
inline BoardImage render_board(const RayMap& m, const CheckerboardSpec& b, const Eigen::Matrix3d& R,
                               const Eigen::Vector3d& t, std::uint64_t seed, const std::string& name) {
  constexpr int kSub = 16;
  BoardImage img;
  img.name = name;
  img.bit_depth = 8;
  img.image = Image<std::uint16_t>(m.width, m.height);
  const Eigen::Vector3d n = R.col(2);
  const double nd = n.dot(t);
  const double sq = b.square_mm;
  const auto value = [&](const Eigen::Vector2d& xn) {
    const Eigen::Vector3d ray(xn.x(), xn.y(), 1.0);
    const double den = n.dot(ray);
    if (std::abs(den) <= 1e-12) return 128.0;
    const Eigen::Vector3d B = R.transpose() * ((nd / den) * ray - t);
    const double i = std::floor(B.x() / sq), j = std::floor(B.y() / sq);  // square (i, j): corners at i, i+1
    if (!(i >= -2 && i <= b.cols && j >= -2 && j <= b.rows)) return 128.0;
    const bool margin = i == -2 || j == -2 || i == b.cols || j == b.rows;
    return margin ? 220.0 : ((static_cast<long>(i + j) & 1) ? 220.0 : 30.0);
  };
  std::vector<double> lum(static_cast<std::size_t>(m.width * m.height));
  // A pixel whose four corners and centre see the same value lies inside
  // one square (squares are > 50 px wide here); only the others, along the
  // edges, are integrated over a kSub x kSub grid.
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x) {
      const Eigen::Vector2d &c00 = m.corner(x, y), &c10 = m.corner(x + 1, y), &c01 = m.corner(x, y + 1),
                            &c11 = m.corner(x + 1, y + 1);
      const double v00 = value(c00);
      double& out = lum[static_cast<std::size_t>(y * m.width + x)];
      if (value(c10) == v00 && value(c01) == v00 && value(c11) == v00 && value(0.25 * (c00 + c10 + c01 + c11)) == v00) {
        out = v00;
        continue;
      }
      double acc = 0;
      for (int sy = 0; sy < kSub; ++sy)
        for (int sx = 0; sx < kSub; ++sx) {
          const double a = (sx + 0.5) / kSub, bb = (sy + 0.5) / kSub;
          acc += value((1 - bb) * ((1 - a) * c00 + a * c10) + bb * ((1 - a) * c01 + a * c11));
        }
      out = acc / (kSub * kSub);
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

inline CheckerboardSpec standard_board() { return {9, 6, 25.0}; }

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

// Views that fill the field, corners included (where the distortion is
// largest and an extrapolated fit is worst): board centres on a 5 x 3 grid
// over the image, each tilted 20-30 deg toward the image centre and
// alternately about the other axis, 600-760 mm away, plus two views near
// the centre rotated in-plane. Views that would leave the image (with
// `margin_px`) are moved toward the centre until they fit.
inline std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> board_poses_filling(const CameraModel& c,
                                                                                    const CheckerboardSpec& b,
                                                                                    double margin_px = 20);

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

inline std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> board_poses_filling(const CameraModel& c,
                                                                                    const CheckerboardSpec& b,
                                                                                    double margin_px) {
  const double w = (b.cols - 1) * b.square_mm, h = (b.rows - 1) * b.square_mm;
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
      const double z = 600 + 40 * (k % 5);
      // Image position as a fraction of the half field; tilt toward the centre.
      const double ay = -22.0 * gx / 2 + (gx == 0 ? (k % 2 ? 25 : -25) : 0);
      const double ax = 22.0 * gy + (gy == 0 ? (k % 2 ? -20 : 20) : 0);
      const double az = (k % 3 - 1) * 10.0;
      for (double shrink = 1.0; shrink > 0.2; shrink -= 0.05) {
        const double fx = 0.7 * shrink * gx, fy = 0.9 * shrink * gy;  // of the half field
        const Eigen::Vector3d centre(fx * z * (0.5 * c.width) / c.K(0, 0), fy * z * (0.5 * c.height) / c.K(1, 1), z);
        const auto p = pose(ax, ay, az, centre);
        if (board_visible(c, b, p.first, p.second, margin_px)) {
          out.push_back(p);
          break;
        }
      }
    }
  for (double az : {30.0, -60.0}) {
    const auto p = pose(15, -15, az, Eigen::Vector3d(0, 0, 700));
    if (board_visible(c, b, p.first, p.second, margin_px)) out.push_back(p);
  }
  return out;
}

// The tests' camera calibration set: 25 views of the 9 x 6, 25 mm board
// (the 15 that fill the field, then the 10 spread near the centre) seen by
// the section 6.1 camera, rendered once per test binary.
inline const std::vector<BoardImage>& standard_board_images(const CameraModel& c) {
  static const std::vector<BoardImage> images = [&c] {
    const CheckerboardSpec b = standard_board();
    auto views = board_poses_filling(c, b);
    const auto spread = board_poses(b);
    views.insert(views.end(), spread.begin(), spread.end());
    const RayMap map(c);
    // Two workers (the machine's cores; each view has its own seed, so the
    // images do not depend on the split).
    std::vector<BoardImage> out(views.size());
    const auto work = [&](std::size_t first) {
      for (std::size_t i = first; i < views.size(); i += 2)
        out[i] = render_board(map, b, views[i].first, views[i].second, i + 1, "board_" + std::to_string(i + 1) + ".png");
    };
    std::thread other(work, 1);
    work(0);
    other.join();
    return out;
  }();
  return images;
}

// The rotation that best aligns the rays of `cam` with those of `truth`
// (Kabsch over a pixel grid). The camera frame is defined by the
// intrinsics (a principal point 0.3 px off turns it by 0.007 deg), so a
// screen pose calibrated through estimated intrinsics is compared in the
// truth's frame through this rotation, as CameraIntrinsics.* does.
struct RayAlignment {
  Eigen::Matrix3d R;
  double rms_px = 0, max_px = 0;  // ray angle after the rotation, times f
};

inline RayAlignment align_rays(const CameraModel& cam, const CameraModel& truth) {
  std::vector<Eigen::Vector3d> rt, rc;
  for (int y = 0; y < truth.height; y += 40)
    for (int x = 0; x < truth.width; x += 40) {
      rt.push_back(pixel_ray_camera(truth, Eigen::Vector2d(x, y)));
      rc.push_back(pixel_ray_camera(cam, Eigen::Vector2d(x, y)));
    }
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < rt.size(); ++i) H += rc[i] * rt[i].transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
  RayAlignment a;
  a.R = svd.matrixV() * D * svd.matrixU().transpose();
  double ss = 0;
  for (std::size_t i = 0; i < rt.size(); ++i) {
    const double e = std::acos(std::clamp((a.R * rc[i]).dot(rt[i]), -1.0, 1.0)) * truth.K(0, 0);
    a.max_px = std::max(a.max_px, e);
    ss += e * e;
  }
  a.rms_px = std::sqrt(ss / static_cast<double>(rt.size()));
  return a;
}

}  // namespace pmd::calibtest
