// Simulated truth for the calibration tests: the paper's section 6.1 rig
// (sim::default_scene), a flat mirror on the stage in several poses, and
// exact camera-pixel -> screen correspondences traced through each mirror
// (sim::Tracer) plus Gaussian phase noise.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include <gtest/gtest.h>

#include "metrology/calibration/mirror.hpp"
#include "must.hpp"
#include "metrology/calibration/observations.hpp"
#include "metrology/fringe/decode.hpp"
#include "metrology/geometry/rotation.hpp"
#include "sim/mirror.hpp"
#include "sim/render.hpp"
#include "sim/rng.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

namespace pmd::calibtest {

// The simulator's mirror poses (sim/mirror.hpp), which the simulated tool
// places for "sim-mirror-K".
using MirrorPoseSpec = sim::MirrorPose;

inline std::vector<MirrorPoseSpec> twelve_poses() {
  const auto poses = sim::calibration_mirror_poses();
  return {poses.begin(), poses.end()};
}

// The rig with a flat mirror as the "wafer": sim::mirror_scene (found by
// argument-dependent lookup from a MirrorPoseSpec).
using sim::mirror_scene;

// The true mirror plane of a scene with a Plane surface, camera frame.
inline MirrorPlane true_mirror(const sim::Scene& s) {
  const auto& pl = dynamic_cast<const sim::Plane&>(*s.surface);
  const Eigen::Vector3d n_w = Eigen::Vector3d(-pl.slope_x, -pl.slope_y, 1.0).normalized();
  const Eigen::Vector3d p_c = s.camera.R_wc * Eigen::Vector3d(0, 0, pl.z0_mm) + s.camera.t_wc;
  MirrorPlane m;
  m.normal_c = s.camera.R_wc * n_w;
  m.distance_mm = -m.normal_c.dot(p_c);
  return m;
}

// Exact correspondences on a stride grid plus N(0, noise_px^2) on u and v.
inline PoseObservations traced_observations(const sim::Scene& s, int stride, double noise_px, std::uint64_t seed,
                                            const std::string& name) {
  PoseObservations obs;
  obs.name = name;
  const sim::Tracer tracer(s);
  sim::Rng rng(seed);
  for (int y = stride / 2; y < s.camera.height; y += stride)
    for (int x = stride / 2; x < s.camera.width; x += stride) {
      const auto t = tracer.trace(Eigen::Vector2d(x, y));
      if (!t || !t->on_panel) continue;
      obs.pixel.emplace_back(x, y);
      obs.uv.emplace_back(t->uv.x() + noise_px * rng.normal(), t->uv.y() + noise_px * rng.normal());
    }
  return obs;
}

// Angle of a b^T from |a - b|_F = 2 sqrt(2) sin(theta / 2) (exact to
// rounding even for tiny angles, unlike acos of the trace).
inline double rotation_error_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double s = std::min(1.0, (a - b).norm() / (2.0 * std::sqrt(2.0)));
  return 2.0 * std::asin(s) * 180.0 / 3.14159265358979323846;
}

inline double normal_error_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.normalized().cross(b.normalized()).norm(), a.normalized().dot(b.normalized())) * 180.0 /
         3.14159265358979323846;
}

}  // namespace pmd::calibtest

namespace pmd::calibtest {

// A panel sag like Fig. 19: a smooth bulge with a twist, scaled to
// `pv_mm` peak-to-valley over the panel, on a fine bilinear grid.
inline SagGrid injected_sag(const ScreenModel& s, double pv_mm, int nx = 97, int ny = 55) {
  SagGrid g;
  g.nx = nx;
  g.ny = ny;
  g.u0 = 0;
  g.v0 = 0;
  g.du = (s.width_px - 1.0) / (nx - 1);
  g.dv = (s.height_px - 1.0) / (ny - 1);
  g.z_mm.resize(static_cast<std::size_t>(nx * ny));
  double lo = 1e300, hi = -1e300;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const double x = 2.0 * i / (nx - 1) - 1.0, y = 2.0 * j / (ny - 1) - 1.0;
      const double z = std::cos(0.5 * 3.14159265358979 * x) * std::cos(0.4 * 3.14159265358979 * y) + 0.35 * x * y +
                       0.1 * x * x * x;
      g.z_mm[static_cast<std::size_t>(j * nx + i)] = z;
      lo = std::min(lo, z);
      hi = std::max(hi, z);
    }
  for (double& z : g.z_mm) z = (z - lo) / (hi - lo) * pv_mm;
  return g;
}

}  // namespace pmd::calibtest

namespace pmd::calibtest {

// Fringe frames of the scene through the optical forward model, decoded.
inline DecodeResult render_and_decode(const sim::Scene& s) {
  const sim::RenderedSequence seq = test::must(sim::render(s), "render");
  std::vector<CapturedFrame> frames;
  for (std::size_t i = 0; i < seq.frames.size(); ++i) frames.push_back({seq.frames[i], &seq.images[i]});
  // As pmd-lab calibrate decodes: the eroded mask, no edge extension.
  DecodeOptions o;
  o.extend_px = 0;
  return test::must(decode(frames, s.render.bit_depth, s.screen.width_px, s.screen.height_px, o), "decode");
}

}  // namespace pmd::calibtest

namespace pmd::calibtest {

// A rig other than section 6.1's, for checking that the calibration's
// accuracy is not a property of one geometry: the same camera and panel,
// the camera `camera_mm` from the wafer centre at `camera_deg` from the z
// axis (+x side, aimed at the centre), the panel centred on the specular
// ray of the wafer centre `screen_mm` away, facing the wafer and then
// turned by `screen_tilt_deg` about world y (so that it no longer faces the
// ray square on).
inline sim::Scene rig_geometry(double camera_mm, double camera_deg, double screen_mm, double screen_tilt_deg) {
  sim::Scene s = sim::default_scene();
  CameraModel& c = s.camera;
  const double a = deg2rad(camera_deg);
  const Eigen::Vector3d eye(camera_mm * std::sin(a), 0.0, camera_mm * std::cos(a));
  c.R_wc = look_at_R(eye, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitY());
  c.t_wc = -c.R_wc * eye;
  ScreenModel& sc = s.screen;
  const Eigen::Vector3d centre = screen_mm * Eigen::Vector3d(-std::sin(a), 0.0, std::cos(a));
  const Eigen::Matrix3d R_sw =
      Eigen::AngleAxisd(deg2rad(screen_tilt_deg), Eigen::Vector3d::UnitY()).toRotationMatrix() *
      look_at_R(Eigen::Vector3d::Zero(), centre, Eigen::Vector3d::UnitY()).transpose();
  const Eigen::Vector3d origin_s = centre - 0.5 * (sc.width_px - 1) * sc.pitch_u_mm * R_sw.col(0) -
                                   0.5 * (sc.height_px - 1) * sc.pitch_v_mm * R_sw.col(1);
  sc.R_sc = c.R_wc * R_sw;
  sc.t_sc = c.R_wc * origin_s + c.t_wc;
  return s;
}

}  // namespace pmd::calibtest
