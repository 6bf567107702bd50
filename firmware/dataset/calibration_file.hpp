// camera.json and calibration.json (docs/dataset-format.md
// "Calibration datasets and the calibration file"): read, write, validate,
// and check that a calibration applies to a dataset and is not stale.
// The records here are plain values (no solver types) so that `process`
// and the daemon read calibrations without linking the calibration module.
#pragma once

#include <array>
#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

struct Dataset;

inline constexpr const char* kCameraFileFormat = "pmd-camera/1";
inline constexpr const char* kCalibrationFileFormat = "pmd-calibration/1";

// ---------------------------------------------------------------- hashes

// SHA-256 of a file, 64 lower-case hex digits.
Expected<std::string> sha256_file(const std::filesystem::path& path);
// The same of bytes in memory.
Expected<std::string> sha256_bytes(const std::string& bytes);
// SHA-256 of a dataset directory: of the text made of one line
// "<sha256 of file>  <path relative to the dataset>\n" for dataset.json and
// every frame it lists, sorted by relative path. Renaming or moving the
// directory keeps the hash; changing any byte of any frame changes it.
Expected<std::string> sha256_dataset(const std::filesystem::path& dir);

// "2025-11-20T14:03:07Z" (UTC, seconds).
std::string iso8601_utc(std::chrono::system_clock::time_point t);
std::optional<std::chrono::system_clock::time_point> parse_iso8601_utc(const std::string& s);

// A file the calibration came from.
struct SourceRecord {
  std::string role;    // "board_image", "camera", "pose", "stage"
  std::string path;    // as given on the command line
  std::string sha256;  // sha256_file (images, camera.json) or sha256_dataset (datasets)
};

// ---------------------------------------------------------------- camera.json

struct IntrinsicsStdRecord {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::array<double, 5> dist{};  // k1 k2 p1 p2 k3
};

struct BoardImageRecord {
  std::string file;
  bool detected = false;
  double rms_px = 0;  // detected only
};

// One detected board view as the camera fit saw it: the corners' board
// coordinates and pixels, and the board's fitted pose in the camera frame
// (X_c = R X_b + t). Kept in camera.json so that `calibrate screen --joint`
// can refine the board and the mirror data together (joint.hpp) without
// detecting the boards again.
struct BoardViewRecord {
  std::string image;
  std::vector<Eigen::Vector3d> board_mm;
  std::vector<Eigen::Vector2d> pixel;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_mm = Eigen::Vector3d::Zero();
};

// The board the intrinsics were calibrated with, as camera.json's "board"
// records it. A checkerboard counts its inner corners (OpenCV's cols x
// rows); a ChArUco board its squares, its marker size and its dictionary
// (dataset/charuco.hpp's CharucoSpec).
struct BoardRecord {
  std::string type = "checkerboard";  // or "charuco"
  int cols = 0, rows = 0;             // checkerboard: inner corners
  int squares_x = 0, squares_y = 0;   // charuco: squares
  double square_mm = 0;
  double marker_mm = 0;               // charuco
  std::string dictionary;             // charuco: "4x4_50" ... "7x7_1000"
};

// What the camera fit held (camera.json "fit"), so that a later refinement
// (calibrate screen --joint) holds the same: fx = fy, k3 = 0, p1 = p2 = 0.
struct CameraFitRecord {
  bool square_pixels = false, fix_k3 = false, fix_tangential = false;
};

struct CameraFile {
  CameraModel camera;  // intrinsics; the pose is not part of camera.json
  double rms_px = 0;
  IntrinsicsStdRecord std;
  BoardRecord board;
  // Unset in a camera.json written by hand or before the field existed:
  // --joint then holds what the 1-sigma of 0 says was held (k3, p1 p2).
  std::optional<CameraFitRecord> fit;
  std::vector<BoardImageRecord> images;  // every image given, detected or not
  // The detected views, in input order; empty in a camera.json written by
  // hand or before this field existed (then --joint is refused).
  std::vector<BoardViewRecord> views;
  std::vector<SourceRecord> sources;
  std::string created;
  std::vector<std::string> warnings;
};

nlohmann::json camera_file_to_json(const CameraFile& c);
// `file` names the source in errors ("camera.json: std.fx: ...").
Expected<CameraFile> camera_file_from_json(const nlohmann::json& j, const std::string& file);
Status write_camera_file(const std::filesystem::path& path, const CameraFile& c);
Expected<CameraFile> read_camera_file(const std::filesystem::path& path);

// ---------------------------------------------------------------- calibration.json

struct ResidualRecord {
  std::size_t count = 0;
  double rms_mm = 0, rms_px = 0, median_mm = 0, p95_mm = 0, max_mm = 0;
};

struct MirrorRecord {
  std::string dataset;  // as given to --pose
  Eigen::Vector3d normal_c{0, 0, -1};
  double distance_mm = 0;
  double normal_std_deg = 0, distance_std_mm = 0;
  ResidualRecord residuals;
};

struct StageRecord {
  std::string dataset;
  double flat_thickness_mm = 0;
  std::string orientation;  // "notch" | "fiducials"
  double flat_normal_std_deg = 0, flat_distance_std_mm = 0;
  double centre_std_mm = 0, orientation_std_deg = 0;
  double edge_diameter_mm = 0, edge_rms_mm = 0;
  ResidualRecord residuals;
};

struct CalibrationFile {
  CameraModel camera;         // R_wc / t_wc meaningful only if has_stage
  bool has_stage = false;
  ScreenModel screen;         // pose in the camera frame, sag or none
  std::vector<MirrorRecord> mirrors;
  std::optional<StageRecord> stage;
  // Uncertainty (1 sigma).
  double camera_rms_px = 0;
  IntrinsicsStdRecord camera_std;
  Eigen::Vector3d screen_rotation_std_deg{0, 0, 0};
  Eigen::Vector3d screen_translation_std_mm{0, 0, 0};
  double sigma0_mm = 0;       // a posteriori residual std of the final adjustment
  // Residual statistics over all poses, with the sag term and (first
  // adjustment) without it.
  ResidualRecord residuals;
  ResidualRecord residuals_without_sag;
  double sag_pv_mm = 0;
  std::vector<SourceRecord> sources;
  std::string created;        // ISO 8601 UTC
  std::string software;       // e.g. "pmd-lab 0.1.0"
  nlohmann::json method = nlohmann::json::object();  // options used (informational)
  std::vector<std::string> warnings;
};

nlohmann::json calibration_to_json(const CalibrationFile& c);
// Full validation: format string, every block, every number finite,
// uncertainties >= 0, mirrors >= 3, hashes 64 hex digits, a parseable date.
Expected<CalibrationFile> calibration_from_json(const nlohmann::json& j, const std::string& file);
Status write_calibration_file(const std::filesystem::path& path, const CalibrationFile& c);
Expected<CalibrationFile> read_calibration_file(const std::filesystem::path& path);

// What a consumer (pmd-lab process, pmdd) demands of a calibration.
struct CalibrationPolicy {
  std::optional<double> max_age_days;  // older is stale; empty: no limit
  bool require_stage = false;          // the world frame must be measured (pmdd: yes)
  bool verify_sources = false;         // re-hash the source files that still exist; any change is stale
  std::chrono::system_clock::time_point now = std::chrono::system_clock::now();
};

// Refuses a stale calibration (too old, created in the future, changed
// sources, no stage frame when required). One line naming `file` and the
// field, e.g. "cal.json: created: 2025-01-02T00:00:00Z is 41.3 days old,
// the limit is 30 days: recalibrate (docs/calibration.md)".
Status check_calibration(const CalibrationFile& c, const std::string& file, const CalibrationPolicy& policy);
// Refuses a calibration made for another camera or panel than `ds`
// (image size, panel size and pitch).
Status check_calibration_matches(const CalibrationFile& c, const std::string& file, const Dataset& ds,
                                 const std::string& dataset_name);
// Takes camera and screen from the calibration (process --calibration).
// Without a stage frame the dataset's camera pose is kept and the screen
// pose, which the calibration gives relative to the camera, still applies.
void apply_calibration(const CalibrationFile& c, Dataset& ds);

}  // namespace pmd
