// The offline dataset directory (docs/dataset-format.md):
// dataset.json plus frames/ of grayscale PNGs.
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/fringe/decode.hpp"
#include "metrology/fringe/pattern.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd {

inline constexpr const char* kDatasetFormat = "pmd-dataset/1";

struct WaferInfo {
  double diameter_mm = 300.0;
  double nominal_z_mm = 0.0;
  double seed_x_mm = 0.0, seed_y_mm = 0.0;
};

struct DatasetFrame {
  FringeFrame shown;
  std::string file;  // relative to the dataset directory
};

struct Dataset {
  CameraModel camera;
  int bit_depth = 12;
  ScreenModel screen;
  std::optional<WaferInfo> wafer;  // absent in calibration (mirror) datasets
  std::vector<DatasetFrame> frames;
  nlohmann::json truth = nlohmann::json::object();
};

enum class DatasetKind {
  kMeasurement,  // camera and screen poses and the wafer block are required
  kCalibration,  // poses and wafer may be null or absent
};

// Reads and validates dataset.json in `dir`. Errors name the file and the
// key path, e.g. "DIR/dataset.json: frames[3].axis: must be \"u\" or \"v\"".
Expected<Dataset> read_dataset(const std::filesystem::path& dir, DatasetKind kind = DatasetKind::kMeasurement);

// The same checks on a parsed document (errors name the key path only).
Expected<Dataset> dataset_from_json(const nlohmann::json& j, DatasetKind kind = DatasetKind::kMeasurement);

// Loads every frame, checking that it stays inside `dir`, exists, declares
// the camera's size in its header (checked before decoding), decodes and
// fits the bit depth. Errors name the frame file.
Expected<std::vector<Image<std::uint16_t>>> load_frames(const std::filesystem::path& dir, const Dataset& ds);

// Frame i alone, with load_frames()'s checks.
Expected<Image<std::uint16_t>> load_frame(const std::filesystem::path& dir, const Dataset& ds, std::size_t i);

// Decodes the frames as they are read, each group of phase steps let go
// once folded (SequenceDecoder): for frames listed in the order of
// FringeSequence::frames(), 8 of 48 frames in memory instead of all. The
// same bits as decode() of load_frames(). A frame file's problem names the
// file; a problem of what dataset.json says of the frames names the field,
// after "<dir>/dataset.json: ".
Expected<DecodeResult> decode_dataset_frames(const std::filesystem::path& dir, const Dataset& ds, const DecodeOptions& options);

// The same without the "<dir>/dataset.json: " prefix, and saying which part
// failed: a frame file (pmdd: the store's problem, 503) or the frames.
// `on_frame`, when set, is called after each frame is read and added (the
// natural checkpoint: progress, and false to stop there, which is
// kCancelled naming "frames").
enum class DatasetDecodeStep { kFrameFile, kFrames };
using DatasetDecodeProgress = std::function<bool(std::size_t done, std::size_t total)>;
Expected<DecodeResult> decode_dataset_frames(const std::filesystem::path& dir, const Dataset& ds, const DecodeOptions& options,
                                             DatasetDecodeStep& failed, const DatasetDecodeProgress& on_frame = {});

// Frames paired with what was shown, for decode().
std::vector<CapturedFrame> captured_frames(const Dataset& ds, const std::vector<Image<std::uint16_t>>& images);

nlohmann::json dataset_to_json(const Dataset& ds);

// Writes the whole dataset atomically (the directory appears complete or not
// at all). ds.frames[i].file names where images[i] goes.
Status write_dataset(const std::filesystem::path& dir, const Dataset& ds,
                     const std::vector<Image<std::uint16_t>>& images);

// Conventional frame file name: "frames/u_T4080_n3.png".
std::string frame_file_name(const FringeFrame& f);

// A frame pmdd keeps (keep_raw_frames), by its place k in the capture:
// "frame_007.png", in the spool and under a result's frames/; the
// simulated camera's replay reads them by the same name.
std::string kept_frame_name(std::size_t k);

}  // namespace pmd
