// The flat mirror of the screen calibration (docs/calibration.md step 2)
// in the simulated world: its poses on the stage and the scene of the rig
// with it as the "wafer". The simulated tool places pose K for the wafer
// id "sim-mirror-K"; the calibration tests render the same poses offline.
#pragma once

#include <span>

#include "sim/scene.hpp"

namespace pmd::sim {

// A mirror pose: tilts (deg) about world x and y, height of its centre.
struct MirrorPose {
  double tilt_x_deg = 0, tilt_y_deg = 0, z0_mm = 0;
};

// Twelve poses tilted by 3-5 deg about both axes at several heights (the
// paper: datasets of twelve poses); any prefix of three or more is tilted
// about both axes, which the closed-form start needs.
std::span<const MirrorPose> calibration_mirror_poses();

// The mirror's diameter: larger than a 300 mm wafer, so that it fills the
// view the tool's recipes decode.
inline constexpr double kCalibrationMirrorDiameterMm = 340.0;

// The rig with a flat mirror (a disc without a notch) in pose `p`.
Scene mirror_scene(const Scene& rig, const MirrorPose& p, double diameter_mm = kCalibrationMirrorDiameterMm);

}  // namespace pmd::sim
