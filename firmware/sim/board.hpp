// A checkerboard before the simulated camera (docs/calibration.md step 1):
// its image through the camera model's own distortion, 16x16 supersampling
// along the edges (the exact pixel footprint, bilinear between the traced
// rays of its corners), a Gaussian lens blur of 1 px, white/black at
// 220/30 of 255 and grey 128 beyond a one-square white margin, plus
// Gaussian noise of 1 level. (2x2 box sampling quantises an edge's position
// to a quarter pixel and biases every corner by ~0.1 px.) The board poses
// the calibration tests use and the simulated tool places for
// "sim-board-K".
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "metrology/core/grid.hpp"
#include "metrology/geometry/camera.hpp"

namespace pmd::sim {

// cols x rows inner corners of `square_mm` squares; the first inner corner
// is the board origin.
struct Checkerboard {
  int cols = 9, rows = 6;
  double square_mm = 25.0;
};
inline constexpr Checkerboard kCalibrationBoard{9, 6, 25.0};

// A board pose: X_c = R X_b + t.
using BoardPose = std::pair<Eigen::Matrix3d, Eigen::Vector3d>;

// Undistorted normalised coordinates of every pixel corner (x - 0.5,
// y - 0.5), (width + 1) x (height + 1), computed once per camera.
struct PixelCornerRays {
  int width = 0, height = 0;
  std::vector<Eigen::Vector2d> xn;
  explicit PixelCornerRays(const CameraModel& c);
  const Eigen::Vector2d& corner(int x, int y) const { return xn[static_cast<std::size_t>(y * (width + 1) + x)]; }
};

// Separable Gaussian blur of a w x h image, clamped at the borders.
void gaussian_blur(std::vector<double>& img, int w, int h, double sigma);

// The board's image, levels 0 .. 255, with noise seeded by `seed`.
Image<std::uint16_t> render_checkerboard(const PixelCornerRays& rays, const Checkerboard& b, const BoardPose& pose, std::uint64_t seed);

// Every corner of the board inside the image with `margin_px` to spare?
bool board_visible(const CameraModel& c, const Checkerboard& b, const BoardPose& pose, double margin_px = 20);

// Ten poses spread over the field and tilted up to ~35 deg, 600-800 mm away.
std::vector<BoardPose> spread_board_poses(const Checkerboard& b);

// Views that fill the field, corners included (where the distortion is
// largest and an extrapolated fit is worst): board centres on a 5 x 3 grid
// over the image, each tilted 20-30 deg toward the image centre and
// alternately about the other axis, 600-760 mm away, plus two views near
// the centre rotated in-plane. Views that would leave the image (with
// `margin_px`) are moved toward the centre until they fit.
std::vector<BoardPose> filling_board_poses(const CameraModel& c, const Checkerboard& b, double margin_px = 20);

// The calibration set of camera `c`: the filling views, then the spread
// ones (25 for the section 6.1 camera and kCalibrationBoard).
std::vector<BoardPose> calibration_board_poses(const CameraModel& c, const Checkerboard& b = kCalibrationBoard);

}  // namespace pmd::sim
