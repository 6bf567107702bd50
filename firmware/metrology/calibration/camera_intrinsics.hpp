// Step 1 of section 3: camera intrinsics (K and OpenCV's k1, k2, p1, p2, k3)
// from images of a checkerboard, with OpenCV. The result reports its own
// quality: RMS reprojection error, per-image errors, the standard deviation
// of every parameter from the covariance of the fit, and every image that
// did not detect (listed, never silently dropped).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"

namespace pmd {

// A planar checkerboard. cols x rows counts INNER corners (where four
// squares meet), as OpenCV does: a board of 10 x 7 squares is 9 x 6.
struct CheckerboardSpec {
  int cols = 0, rows = 0;
  double square_mm = 0;
};

Status validate(const CheckerboardSpec& board);

// One grayscale image of the board (raw counts of `bit_depth` bits).
struct BoardImage {
  std::string name;  // file name, for reports and errors
  Image<std::uint16_t> image;
  int bit_depth = 8;
};

struct CameraCalibrationOptions {
  // Fewer detected images than this is an error listing the ones that failed.
  int min_images = 4;
  // k3 is poorly determined for a narrow (16 mm) lens with few views; fixing
  // it at 0 is the usual choice then. Off by default: its std is reported.
  bool fix_k3 = false;
  bool fix_tangential = false;  // p1 = p2 = 0
  // fx = fy: a sensor with square pixels (most machine-vision sensors; the
  // section 6.1 camera's are 5.86 x 5.86 um). A free aspect ratio that the
  // views determine poorly shows up as astigmatism in every measurement.
  bool square_pixels = false;
  // Images whose own RMS exceeds this are reported in warnings (motion blur,
  // a bent board, a misdetection); they stay in the fit.
  double warn_view_rms_px = 1.0;
};

// One standard deviation of each intrinsic parameter, pixels (fx, fy, cx,
// cy) and dimensionless (dist), from OpenCV's covariance of the fit scaled
// by the residual variance. Fixed parameters have 0.
struct IntrinsicsStd {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::array<double, 5> dist{};  // k1, k2, p1, p2, k3
};

struct BoardView {
  std::string name;
  bool detected = false;
  int corners = 0;      // detected corners (cols*rows when detected)
  double rms_px = 0;    // this image's reprojection RMS (detected only)
};

// What a detector found in one image: each seen board point (board frame,
// mm, z = 0) and its sub-pixel position. A checkerboard gives all of its
// corners or none; a ChArUco board (dataset/charuco.hpp) the ones it saw,
// so a view may show only part of the board. Fewer than
// kMinBoardCorners points: the view counts as not detected.
struct BoardCorners {
  std::string name;  // the image, for reports and errors
  std::vector<Eigen::Vector3d> board_mm;
  std::vector<Eigen::Vector2d> pixel;

  std::size_t size() const { return pixel.size(); }
};
inline constexpr std::size_t kMinBoardCorners = 6;

// A board's pose in the camera frame, X_c = R X_b + t.
struct BoardPose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
};

struct CameraCalibration {
  CameraModel camera;  // intrinsics; R_wc = I, t_wc = 0 (the stage frame comes later)
  double rms_px = 0;   // over every corner of every detected image
  IntrinsicsStd std;
  std::vector<BoardView> views;  // every input image, in input order
  // The detected views only, in input order: their corners and the fitted
  // board poses (the start of a joint refinement, joint.hpp).
  std::vector<BoardCorners> corners;
  std::vector<BoardPose> board_poses;
  std::vector<std::string> warnings;

  std::vector<std::string> undetected() const;
};

// Detects the inner corners (sub-pixel) of one image; empty if the board is
// not found. Corner order is OpenCV's.
std::optional<std::vector<Eigen::Vector2d>> detect_checkerboard(const BoardImage& image,
                                                                const CheckerboardSpec& board);

// Detects the board in every image and calibrates. Errors: invalid board
// ("board"), images of different sizes or bit depths (naming the image: the
// set mixes camera settings), fewer than min_images detections (naming the
// images that did not detect), a fit that fails (kNumerical).
Expected<CameraCalibration> calibrate_camera(std::span<const BoardImage> images, const CheckerboardSpec& board,
                                             const CameraCalibrationOptions& options = {});

// The same from corners a detector already found (a ChArUco detector
// outside metrology, or a file), one entry per image of a width x height
// camera; an entry with fewer than kMinBoardCorners points is an image
// that did not detect. Errors: a bad size, points and pixels of different
// counts or non-finite (naming the image), too few detected images
// (listing those that failed), a fit that fails (kNumerical).
Expected<CameraCalibration> calibrate_camera_from_corners(std::span<const BoardCorners> views, int width, int height,
                                                          const CameraCalibrationOptions& options = {});

}  // namespace pmd
