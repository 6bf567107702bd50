#include "sim/board.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

#include "sim/rng.hpp"

namespace pmd::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Matrix3d rotation_zyx_deg(double ax, double ay, double az) {
  return (Eigen::AngleAxisd(az * kPi / 180, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(ay * kPi / 180, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(ax * kPi / 180, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// The pose whose board centre is at `centre`.
BoardPose centred(const Checkerboard& b, const Eigen::Matrix3d& R, const Eigen::Vector3d& centre) {
  const double w = (b.cols - 1) * b.square_mm, h = (b.rows - 1) * b.square_mm;
  return {R, centre - R * Eigen::Vector3d(0.5 * w, 0.5 * h, 0)};
}

}  // namespace

PixelCornerRays::PixelCornerRays(const CameraModel& c)
    : width(c.width), height(c.height), xn(static_cast<std::size_t>((c.width + 1) * (c.height + 1))) {
  std::size_t k = 0;
  for (int y = 0; y <= height; ++y)
    for (int x = 0; x <= width; ++x) {
      const Eigen::Vector3d r = pixel_ray_camera(c, Eigen::Vector2d(x - 0.5, y - 0.5));
      xn[k++] = r.head<2>() / r.z();
    }
}

void gaussian_blur(std::vector<double>& img, int w, int h, double sigma) {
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

Image<std::uint16_t> render_checkerboard(const PixelCornerRays& m, const Checkerboard& b, const BoardPose& pose, std::uint64_t seed) {
  constexpr int kSub = 16;
  // Named references, not a structured binding: a lambda below uses them
  // (clang 14, the fuzz build's, cannot capture a binding).
  const Eigen::Matrix3d& R = pose.first;
  const Eigen::Vector3d& t = pose.second;
  Image<std::uint16_t> img(m.width, m.height);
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
      const Eigen::Vector2d &c00 = m.corner(x, y), &c10 = m.corner(x + 1, y), &c01 = m.corner(x, y + 1), &c11 = m.corner(x + 1, y + 1);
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
  Rng rng(seed);
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x) {
      const double v = lum[static_cast<std::size_t>(y * m.width + x)] + 1.0 * rng.normal();
      img(x, y) = static_cast<std::uint16_t>(std::clamp(std::lround(v), 0L, 255L));
    }
  return img;
}

bool board_visible(const CameraModel& c, const Checkerboard& b, const BoardPose& pose, double margin_px) {
  const auto& [R, t] = pose;
  for (int j = -1; j <= b.rows; ++j)
    for (int i = -1; i <= b.cols; ++i) {
      const Eigen::Vector2d p = project_camera(c, R * Eigen::Vector3d(i * b.square_mm, j * b.square_mm, 0) + t);
      if (!(p.x() > margin_px && p.y() > margin_px && p.x() < c.width - 1 - margin_px && p.y() < c.height - 1 - margin_px))
        return false;
    }
  return true;
}

std::vector<BoardPose> spread_board_poses(const Checkerboard& b) {
  struct P {
    double ax, ay, az, x, y, z;
  };
  static constexpr P kPoses[] = {{0, 0, 0, 0, 0, 650},          {25, 0, 5, -70, -30, 600},    {-25, 10, -5, 70, 30, 620},
                                 {0, 30, 10, 60, -40, 700},      {10, -30, 0, -60, 40, 680},   {30, 20, 15, -30, 30, 700},
                                 {-30, -20, -10, 30, -30, 700},  {20, -25, 30, 70, 15, 760},   {-15, 30, -30, -70, -15, 740},
                                 {35, 0, 90, 0, 0, 800}};
  std::vector<BoardPose> out;
  for (const P& p : kPoses) out.push_back(centred(b, rotation_zyx_deg(p.ax, p.ay, p.az), Eigen::Vector3d(p.x, p.y, p.z)));
  return out;
}

std::vector<BoardPose> filling_board_poses(const CameraModel& c, const Checkerboard& b, double margin_px) {
  std::vector<BoardPose> out;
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
        const BoardPose p = centred(b, rotation_zyx_deg(ax, ay, az), centre);
        if (board_visible(c, b, p, margin_px)) {
          out.push_back(p);
          break;
        }
      }
    }
  for (double az : {30.0, -60.0}) {
    const BoardPose p = centred(b, rotation_zyx_deg(15, -15, az), Eigen::Vector3d(0, 0, 700));
    if (board_visible(c, b, p, margin_px)) out.push_back(p);
  }
  return out;
}

std::vector<BoardPose> calibration_board_poses(const CameraModel& c, const Checkerboard& b) {
  std::vector<BoardPose> views = filling_board_poses(c, b);
  const std::vector<BoardPose> spread = spread_board_poses(b);
  views.insert(views.end(), spread.begin(), spread.end());
  return views;
}

}  // namespace pmd::sim
