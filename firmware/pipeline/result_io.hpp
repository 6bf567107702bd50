// Result directories (docs/dataset-format.md "Result"): the maps
// of a measurement as float32 TIFF in reporting units (height um, slopes
// rad, curvature 1/m, stress MPa) plus summary.json.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/stoney.hpp"
#include "metrology/analysis/verification.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "pipeline/measure.hpp"

namespace pmd {

inline constexpr const char* kResultFormat = "pmd-result/1";

// Writes the maps and summary.json of a measurement into `dir` (an existing,
// usually temporary, directory: see write_directory_atomic). `extra` is
// merged into summary.json (source dataset, options, ...).
Status write_measurement_files(const std::filesystem::path& dir, const MeasurementResult& m,
                               const nlohmann::json& extra);

// summary.json's uncertainty.calibration: per screen-pose parameter at +1
// sigma, the mean-curvature change (1/m), and their root sum of squares;
// what the stress step reads back from a pre and a post.
// summary.json's "options" block: how the maps were made (grid, aperture,
// integrator, rounds, curvature window and its resolution, the screen's
// sag compensation, the integration seed). pmdd and pmd-lab write the same.
nlohmann::json processing_options_json(const ProcessOptions& o, bool screen_sag);

nlohmann::json calibration_uncertainty_json(const std::vector<CalibrationTerm>& terms);

// What a stress computation needs back from a result directory, in the
// internal units (mm, 1/mm).
struct StoredMeasurement {
  Grid grid;
  Map height;
  CurvatureMaps curvature;  // kx, ky, mean (others NaN-filled)
  nlohmann::json summary;
};

// Errors name the directory and file or key.
Expected<StoredMeasurement> read_measurement(const std::filesystem::path& dir);

// The stress maps, their difference inputs and summary.json of
// `pmd-lab stress` into `dir`.
// The stress maps' uncertainty block of a stress summary.json (medians
// of the *_sigma maps, MPa, and the calibration's correlated term); null
// when the maps carry none.
nlohmann::json stress_uncertainty_json(const StressMaps& stress);

// A map beside the standard ones, already in its unit.
struct NamedMap {
  std::string name, unit;
  Map values;
};

// `more` (die_stress with dies, the non-local model's maps) are written
// and listed too.
Status write_stress_files(const std::filesystem::path& dir, const Grid& grid, const StressMaps& stress,
                          const Map& height_change_mm, const Map& mean_curvature_change, const StressSummary& summary,
                          const nlohmann::json& extra, const std::vector<NamedMap>& more = {});

// A reference-sphere verification (docs/calibration.md step 5;
// docs/dataset-format.md "Verification directory"): what was judged and
// with what, for verification.json. pmd-lab calibrate verify and pmdd's
// Calibration.Verify write the same file.
struct VerificationInputs {
  std::string calibration_file;    // the file as the writer knows it (a path)
  std::string calibration_sha256;  // what measurements record as the calibration id
  bool screen_sag_compensation = true;
  double radius_mm = 0;            // nominal, signed as SphereFit
  double diameter_mm = 0;          // the aperture reconstructed
  double edge_exclusion_mm = 0;
  SphereTolerance tolerance;
  std::string date;                // ISO 8601 UTC
  bool picture = false;            // the writer adds sphere_residual.png (pmd-lab's heatmap)
};

// A verification's result directory: what write_measurement_files writes,
// plus verification.json and sphere_residual.tif (um, float32); summary.json
// carries the verification block and lists sphere_residual among its maps.
Status write_verification_result(const std::filesystem::path& dir, const MeasurementResult& m, const nlohmann::json& extra,
                                 const VerificationInputs& in, const SphereVerification& v);

// Reading a result directory: what the API serves and the controller
// checks. Only this module knows the files' names and layout.

// Every map a done result lists, in summary.json's order, then
// stress/summary.json's and study/summary.json's when present.
struct ResultMap {
  std::string name, unit;
  std::filesystem::path path;  // the float32 TIFF
  Grid grid;
};
Expected<std::vector<ResultMap>> list_result_maps(const std::filesystem::path& dir);
// The kept raw frames (frames/*.png), in order; none when not kept.
std::vector<std::filesystem::path> list_result_frames(const std::filesystem::path& dir);
// Every file of a result with its size and CRC32C, recorded in files.json
// as the result is made (the last file written), so that a reader (the
// API's GetSummary) need not read the maps again to answer them. The
// checksum is the caller's (the API's CRC32C, pmd/protocol/crc32c.hpp:
// results does not link the protocol).
struct ResultFile {
  std::uint64_t bytes = 0;
  std::uint32_t crc32c = 0;
};
using ResultChecksum = std::function<std::uint32_t(std::string_view bytes)>;
Status write_result_file_list(const std::filesystem::path& dir, const ResultChecksum& crc32c);
// By path relative to the result ("stress/stress_mean.tif"); empty when
// the result has no files.json (made by a pmdd before it was recorded).
Expected<std::map<std::string, ResultFile>> read_result_file_list(const std::filesystem::path& dir);

// summary.json as stored (its bytes), and parsed.
Expected<std::string> read_summary_text(const std::filesystem::path& dir);
Expected<nlohmann::json> read_summary(const std::filesystem::path& dir);
// summary.json rewritten (atomically) with `block` under `key`.
Status add_to_summary(const std::filesystem::path& dir, const std::string& key, const nlohmann::json& block);

// A verification's verdict as verification.json stores it.
struct StoredVerification {
  std::string calibration_sha256;
  bool passed = false;
  double nominal_radius_mm = 0, measured_radius_mm = 0, radius_error_pct = 0;
  double residual_pv_um = 0, residual_rms_um = 0;
  std::uint64_t nodes = 0;
  std::vector<std::string> exceeded;
  std::string json_text;  // the file's bytes
};
Expected<StoredVerification> read_verification(const std::filesystem::path& dir);

}  // namespace pmd
