// Reconstruction by the reprojection-constraint (RC) iteration (paper
// section 4.1, Figs. 6b and 7).
//
// A uniform grid in the world frame is fixed by the recipe (spacing,
// aperture). Heights start at the seed plane z = seed_z. Each round
// reprojects every grid point (x, y, z) into the camera (with distortion),
// samples the decoded screen coordinates there (eq. 8), forms the screen
// point (sag included), computes the slopes by eq. 1, integrates them, and
// takes the result as the new heights; the rounds stop when the largest
// height change is below the tolerance or after max_rounds. Because the
// grid never moves, the integration mask is the same every round and the
// factorization is reused (IntegrationCache).
#pragma once

#include <functional>
#include <vector>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"
#include "metrology/integration/integrate.hpp"

namespace pmd {

// Decoded absolute screen coordinates on the camera grid, NaN = no data.
struct ScreenCoordinates {
  const Image<float>* u = nullptr;
  const Image<float>* v = nullptr;
};

struct RcRound;

struct RcOptions {
  Grid grid;                   // where heights are reconstructed (world frame, mm)
  double aperture_mm = 300.0;  // diameter of the disc (centred at the origin) to reconstruct
  int max_rounds = 4;
  double tolerance_mm = 1e-6;  // stop when max |z_new - z_old| is below this
  Integrator integrator = Integrator::kSlih;
  double seed_x_mm = 0.0, seed_y_mm = 0.0;
  double seed_z_mm = 0.0;      // known height at the seed: the support plane
  // Round 1 keeps a node only if its reprojection may move by this much
  // (camera px) and still find a complete bilinear cell of decoded data, so
  // later rounds keep the same mask. 0.5 px covers the move from the seed
  // plane to a 200 um bow at 0.25 mm per pixel (docs/decisions.md).
  double mask_margin_px = 0.5;
  // Islands of data not connected to the seed (a reflective patch cut off
  // by dark dies and the rim): bridged, so their slopes, curvatures and
  // heights are measured too (IslandPolicy::kBridge).
  IslandPolicy islands = IslandPolicy::kBridge;
  // After each round (its number, change and time): a daemon's progress
  // and its abort. Returning false stops the reconstruction with
  // kCancelled, naming the round (field "rounds").
  std::function<bool(const RcRound&)> on_round;

  static RcOptions for_wafer(double diameter_mm, double spacing_mm) {
    RcOptions o;
    o.grid = Grid::centered(diameter_mm, spacing_mm);
    o.aperture_mm = diameter_mm;
    return o;
  }
};

Status validate(const RcOptions& options);

struct RcRound {
  int round = 0;
  double max_change_mm = 0;  // largest |z_new - z_old| over nodes valid in both
  double pv_change_mm = 0;   // PV of z_new - z_old
  std::size_t nodes = 0;     // nodes integrated
  bool cache_hit = false;
  double seconds = 0;
};

struct RcResult {
  Map height;             // mm, world frame, NaN outside the data
  Map slope_x, slope_y;   // at the final heights
  std::vector<RcRound> rounds;
  bool converged = false;  // last change below tolerance
  IntegrationReport integration;  // of the last round
};

// Errors (field): the options' fields; "u"/"v" (maps of different size or
// not the camera's); "aperture" (no grid node sees decoded data).
Expected<RcResult> reconstruct_rc(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen,
                                  const RcOptions& options, IntegrationCache* cache = nullptr);

// One RC step alone: slopes at the given heights (NaN where the grid node
// does not reproject onto decoded data). Exposed for tests and the OC
// comparison.
void rc_slopes(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen, const Map& height,
               Map* slope_x, Map* slope_y);
// The same, keeping only nodes whose reprojection lies margin_px inside the
// decoded data.
void rc_slopes_with_margin(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen,
                           const Map& height, double margin_px, Map* slope_x, Map* slope_y);

}  // namespace pmd
