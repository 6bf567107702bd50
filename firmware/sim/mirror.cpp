#include "sim/mirror.hpp"

#include <cmath>
#include <memory>

#include "metrology/geometry/rotation.hpp"
#include "sim/surface.hpp"

namespace pmd::sim {

std::span<const MirrorPose> calibration_mirror_poses() {
  static constexpr MirrorPose kPoses[] = {{0, 0, 0},    {4, 0, 5},  {0, 4, 10},   {-4, 0, -5}, {0, -4, -10}, {3, 3, 0},
                                          {-3, 3, 5},   {3, -3, -5}, {-3, -3, 8}, {5, 2, -8},  {-2, 5, 3},   {2, -5, -3}};
  return kPoses;
}

Scene mirror_scene(const Scene& rig, const MirrorPose& p, double diameter_mm) {
  Scene s = rig;
  // A tilt about x is a slope along y, about y one along x.
  s.surface = std::make_shared<Plane>(p.z0_mm, std::tan(deg2rad(p.tilt_y_deg)), std::tan(deg2rad(p.tilt_x_deg)));
  s.wafer.diameter_mm = diameter_mm;
  s.wafer.notch = false;
  s.scattering.clear();
  s.rear.reset();
  return s;
}

}  // namespace pmd::sim
