// The simulated tool's wafers, chosen by wafer id (docs/config.md):
//
//   sim-<diameter mm>-<film stress MPa>[-radial|-gradient|-hotspot][-patterned]
//
// e.g. sim-300-200, sim-200--150-patterned, sim-300-200-radial. Measured as
// pre the wafer is bare (a little bow and a bump, as real wafers have); as
// post or single it carries a 500 nm film at that stress, i.e. the pre
// surface plus the Stoney sphere R = M t_s^2 / (6 t_f sigma) of the
// built-in recipe's substrate (Si(100), 775 um at 300 mm, 725 um at
// 200 mm). "patterned" adds scattering dies that give no data. So a
// pre/post pair has a known truth: the film stress in the id.
//
// A film suffix makes the stress non-uniform (sim_film_stress_mpa: the
// id's stress at the centre) and the post's shape the simulator's plate
// solver's (sim/plate.hpp: a free Kirchhoff disc loaded by the film),
// independent of any stress formula: the truth of the non-local model
// (analysis.stress_model "nonlocal"), which Stoney's local formula misses.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "hal/sample.hpp"
#include "base/status.hpp"
#include "sim/board.hpp"
#include "sim/mirror.hpp"
#include "sim/scene.hpp"

namespace pmd::hal::sim {

enum class SimFilm {
  kUniform,   // the id's stress everywhere
  kRadial,    // sigma (1 + 0.5 r^2 / R^2)
  kGradient,  // sigma (1 + 0.3 x / R)
  kHotSpot,   // sigma (1 + 0.5 exp(-d^2 / 2 w^2)), w = 0.067 D, at (0.13 D, -0.1 D)
};

struct SimWafer {
  double diameter_mm = 300;
  double stress_mpa = 0;
  bool patterned = false;
  SimFilm film = SimFilm::kUniform;
};

// The film stress of a post (or single) of `w` at (x, y) mm, MPa: the truth.
double sim_film_stress_mpa(const SimWafer& w, double x_mm, double y_mm);

// The simulated wafers' substrate and film: what the built-in recipes
// (controller/recipe.cpp default_sim_recipe) describe, so that a pre/post
// pair measured with them has the id's stress as its truth.
struct SimSubstrate {
  const char* material = "si100";
  double thickness_um = 775;
  double film_thickness_nm = 500;
};
SimSubstrate sim_substrate(double diameter_mm);

// Nothing when the id is not of that form (then it is not a sim wafer).
std::optional<SimWafer> parse_sim_wafer_id(const std::string& wafer_id);

// The scene of that wafer on `rig` (its camera, panel and render settings
// are kept), at `stage` of its process, measured by measurement `capture`:
// the noise seed differs per stage and per measurement, so that with a noisy rig
// (render.read_noise_fs, full_well_e) every capture has fresh noise, and a
// measurement of the same id on the same rig the same noise.
Expected<pmd::sim::Scene> sim_wafer_scene(const SimWafer& w, SampleStage stage, const pmd::sim::Scene& rig,
                                          std::uint64_t capture = 0);
// The reference sphere on `rig`, as Calibration.Verify places it.
Expected<pmd::sim::Scene> sim_sphere_scene(const ReferenceSphere& sphere, const pmd::sim::Scene& rig);

// "sim-mirror-K", K = 1 .. 12: the screen calibration's flat mirror in the
// simulator's pose K (sim::calibration_mirror_poses, counted from 1);
// nothing for another id.
std::optional<pmd::sim::MirrorPose> parse_sim_mirror_id(const std::string& wafer_id);
// "sim-board-K", K >= 1: the calibration board (sim::kCalibrationBoard)
// in the simulator's board pose K for this camera
// (sim::calibration_board_poses, counted from 1); nothing for another id.
std::optional<int> parse_sim_board_id(const std::string& wafer_id);
// Its image as the camera records it (counts at the rig's bit depth, fresh
// noise per capture); K beyond the poses is refused naming wafer_id.
Expected<Image<std::uint16_t>> sim_board_image(int k, const pmd::sim::Scene& rig, std::uint64_t capture = 0);
// That mirror on `rig`, with fresh noise per capture as a wafer's.
Expected<pmd::sim::Scene> sim_mirror_scene(const pmd::sim::MirrorPose& pose, const pmd::sim::Scene& rig,
                                           std::uint64_t capture = 0);

}  // namespace pmd::hal::sim
