// Simulated checkerboard images for the camera-intrinsics tests: the
// simulator's board (sim/board.hpp, which the simulated tool shows for
// "sim-board-K") as BoardImage, and the ray alignment that compares a
// calibrated camera with the truth.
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
#include "sim/board.hpp"
#include "sim/rng.hpp"

namespace pmd::calibtest {

// The simulator's board (sim/board.hpp), in the calibration library's types.
using RayMap = sim::PixelCornerRays;
using sim::gaussian_blur;

inline sim::Checkerboard sim_board(const CheckerboardSpec& b) { return {b.cols, b.rows, b.square_mm}; }

// The board (cols x rows inner corners, `square_mm`) with its first inner
// corner at the board origin, posed as X_c = R X_b + t.
inline BoardImage render_board(const RayMap& m, const CheckerboardSpec& b, const Eigen::Matrix3d& R,
                               const Eigen::Vector3d& t, std::uint64_t seed, const std::string& name) {
  BoardImage img;
  img.name = name;
  img.bit_depth = 8;
  img.image = sim::render_checkerboard(m, sim_board(b), {R, t}, seed);
  return img;
}

inline CheckerboardSpec standard_board() {
  return {sim::kCalibrationBoard.cols, sim::kCalibrationBoard.rows, sim::kCalibrationBoard.square_mm};
}

inline std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> board_poses(const CheckerboardSpec& b) {
  return sim::spread_board_poses(sim_board(b));
}

inline std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> board_poses_filling(const CameraModel& c,
                                                                                    const CheckerboardSpec& b,
                                                                                    double margin_px = 20) {
  return sim::filling_board_poses(c, sim_board(b), margin_px);
}

inline bool board_visible(const CameraModel& c, const CheckerboardSpec& b, const Eigen::Matrix3d& R,
                          const Eigen::Vector3d& t, double margin_px = 20) {
  return sim::board_visible(c, sim_board(b), {R, t}, margin_px);
}

// The tests' camera calibration set: 25 views of the 9 x 6, 25 mm board
// (the 15 that fill the field, then the 10 spread near the centre) seen by
// the section 6.1 camera, rendered once per test binary.
inline const std::vector<BoardImage>& standard_board_images(const CameraModel& c) {
  static const std::vector<BoardImage> images = [&c] {
    const CheckerboardSpec b = standard_board();
    const auto views = sim::calibration_board_poses(c, sim_board(b));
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
