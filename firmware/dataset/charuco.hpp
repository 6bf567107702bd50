// ChArUco boards (OpenCV's aruco module, 4.6): a checkerboard whose white
// squares carry ArUco markers, so that every inner corner is identified by
// the markers beside it. A view that shows only part of the board still
// gives its corners, so the views can reach into the image's edges and
// corners, where the lens distortion is largest and a checkerboard (all
// corners or nothing) cannot go.
//
// Detection lives here, not in metrology: metrology builds with OpenCV
// core/calib3d only (DESIGN.md). What it finds, BoardCorners (board point
// and pixel per seen corner), is what calibrate_camera_from_corners()
// (metrology/calibration/camera_intrinsics.hpp) takes.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "metrology/calibration/camera_intrinsics.hpp"
#include "base/status.hpp"

namespace pmd {

struct CharucoSpec {
  int squares_x = 0, squares_y = 0;  // squares along the board's x and y (not inner corners)
  double square_mm = 0, marker_mm = 0;
  // OpenCV's predefined dictionaries: "4x4_50" ... "7x7_1000" (DICT_4X4_50 ...).
  std::string dictionary = "5x5_100";
};

// Sizes >= 3 squares, 0 < marker < square, a known dictionary with at
// least as many markers as the board's white squares; names the field.
Status validate(const CharucoSpec& board);

// The inner corners in OpenCV's charuco id order, board frame (mm, z = 0).
Expected<std::vector<Eigen::Vector3d>> charuco_corners(const CharucoSpec& board);

// The markers as printed, for simulators and for checking a print: each
// marker's corners (board frame, mm; OpenCV's order: the marker image's
// top-left, top-right, bottom-right, bottom-left) and its cells, row-major,
// (bits + 2) per side including the black border, 1 = white.
struct CharucoMarker {
  int id = 0;
  std::array<Eigen::Vector2d, 4> corners_mm;
  int cells_per_side = 0;
  std::vector<std::uint8_t> cells;
};
Expected<std::vector<CharucoMarker>> charuco_markers(const CharucoSpec& board);

// Finds the markers (sub-pixel corners), interpolates the chessboard
// corners between them and refines them to sub-pixel. A view that shows
// too little of the board gives fewer than kMinBoardCorners points and
// counts as not detected downstream; errors only for an invalid board or
// an empty image.
Expected<BoardCorners> detect_charuco(const BoardImage& image, const CharucoSpec& board);

}  // namespace pmd
