// The RC step's arithmetic across a row of nodes (rc_kernels.hpp) against
// the per-node Eigen code it replaces: project_world, screen_point_camera
// and slopes_from_points, bit for bit, on every instruction set this CPU
// runs; and rc_slopes against that per-node loop on a traced wafer seen
// through a distorting lens with a sagging screen.
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "metrology/reconstruction/deflectometry.hpp"
#include "metrology/reconstruction/rc.hpp"
#include "metrology/reconstruction/rc_kernels.hpp"
#include "metrology/reconstruction/sampling.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

namespace pmd::reconstruction_detail {
namespace {

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// The default rig, its camera turned a little further and given every
// distortion term and a skew, its screen a sag: no term of the kernels is
// zero.
sim::Scene awkward_scene(double diameter_mm) {
  sim::Scene s = sim::default_scene(diameter_mm);
  s.camera.dist = {-0.08, 0.02, 4e-4, -3e-4, -0.004};
  s.camera.K(0, 1) = 0.35;
  s.camera.R_wc = s.camera.R_wc * Eigen::AngleAxisd(0.01, Eigen::Vector3d(0.3, 1.0, 0.2).normalized()).toRotationMatrix();
  SagGrid sag;
  sag.nx = 9;
  sag.ny = 7;
  sag.du = s.screen.width_px / 8.0;
  sag.dv = s.screen.height_px / 6.0;
  for (int j = 0; j < sag.ny; ++j)
    for (int i = 0; i < sag.nx; ++i) sag.z_mm.push_back(0.3 * std::sin(0.7 * i) * std::cos(0.5 * j));
  s.screen.sag = sag;
  return s;
}

TEST(RcKernels, EveryInstructionSetProjectsAndReflectsAsThePerNodeCode) {
  const sim::Scene s = awkward_scene(300.0);
  const Projector p = projector(s.camera);
  const Reflector r = reflector(s.camera, s.screen);
  const Eigen::Vector3d C = s.camera.center_w();
  const Eigen::Matrix3d R_cw = s.camera.R_wc.transpose();
  // Odd lengths: every vector loop's remainder is run too.
  const std::size_t n = 1001;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> along(-160.0, 160.0), height(-0.5, 0.5), screen_u(0.0, 3840.0),
      screen_v(0.0, 2160.0);
  std::vector<double> x(n), z(n), u(n), v(n), sag(n);
  const double y = 37.25;
  for (std::size_t k = 0; k < n; ++k) {
    x[k] = along(rng);
    z[k] = height(rng);
    u[k] = screen_u(rng);
    v[k] = screen_v(rng);
    sag[k] = s.screen.sag->at(u[k], v[k]);
  }
  z[17] = 5000.0;  // above the camera: behind it, NaN
  std::vector<double> ref_px(n), ref_py(n), ref_sx(n), ref_sy(n);
  for (std::size_t k = 0; k < n; ++k) {
    const Eigen::Vector3d T(x[k], y, z[k]);
    const Eigen::Vector2d px = project_world(s.camera, T);
    ref_px[k] = px.x();
    ref_py[k] = px.y();
    const Eigen::Vector2d sl = slopes_from_points(T, C, R_cw * (screen_point_camera(s.screen, u[k], v[k]) - s.camera.t_wc));
    ref_sx[k] = sl.x();
    ref_sy[k] = sl.y();
  }
  ASSERT_TRUE(std::isnan(ref_px[17]));
  for (cpu::Isa isa : cpu::supported()) {
    std::vector<double> px(n), py(n), sx(n), sy(n);
    project_row(p, x.data(), y, z.data(), n, px.data(), py.data(), isa);
    slopes_row(r, x.data(), y, z.data(), u.data(), v.data(), sag.data(), n, sx.data(), sy.data(), isa);
    int differ = 0;
    for (std::size_t k = 0; k < n; ++k) {
      const bool both_nan = std::isnan(px[k]) && std::isnan(ref_px[k]) && std::isnan(py[k]) && std::isnan(ref_py[k]);
      if (!both_nan && !(same_bits(px[k], ref_px[k]) && same_bits(py[k], ref_py[k]))) ++differ;
      if (!(same_bits(sx[k], ref_sx[k]) && same_bits(sy[k], ref_sy[k]))) ++differ;
    }
    EXPECT_EQ(differ, 0) << cpu::name(isa);
  }
}

// The per-node loop rc_slopes was before its rows (margin 0).
void per_node_slopes(const ScreenCoordinates& uv, const CameraModel& camera, const ScreenModel& screen,
                     const Map& height, Map* slope_x, Map* slope_y) {
  const Grid& g = height.grid;
  *slope_x = Map(g);
  *slope_y = Map(g);
  const Eigen::Vector3d C = camera.center_w();
  const Eigen::Matrix3d R_cw = camera.R_wc.transpose();
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      if (!std::isfinite(height(i, j))) continue;
      const Eigen::Vector3d T(g.x(i), g.y(j), height(i, j));
      const Eigen::Vector2d px = project_world(camera, T);
      double u, v;
      if (!sample_uv(*uv.u, *uv.v, px.x(), px.y(), &u, &v)) continue;
      const Eigen::Vector2d s = slopes_from_points(T, C, R_cw * (screen_point_camera(screen, u, v) - camera.t_wc));
      (*slope_x)(i, j) = s.x();
      (*slope_y)(i, j) = s.y();
    }
}

TEST(RcKernels, RcSlopesAreThoseOfThePerNodeLoopOnATracedWafer) {
  sim::Scene s = awkward_scene(100.0);
  auto bow = std::make_shared<sim::Biconic>();
  bow->radius_x_mm = 20000.0;
  bow->radius_y_mm = -35000.0;
  s.surface = bow;
  const sim::TruthMaps t = sim::trace_all(s);
  const ScreenCoordinates uv{&t.u, &t.v};
  // Heights a little off the truth, holes among them, on a grid wider than
  // the wafer: rows of every length, nodes that miss the data.
  const Grid g = Grid::centered(110.0, 0.7);
  Map z(g);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i)
      if ((i * 7 + j * 3) % 11 != 0) z(i, j) = bow->height(g.x(i), g.y(j)) + 0.01;
  Map ax, ay, bx, by;
  rc_slopes(uv, s.camera, s.screen, z, &ax, &ay);
  per_node_slopes(uv, s.camera, s.screen, z, &bx, &by);
  std::size_t valid = 0, differ = 0;
  for (std::size_t k = 0; k < ax.v.size(); ++k) {
    valid += std::isfinite(ax.v[k]) ? 1 : 0;
    differ += (same_bits(ax.v[k], bx.v[k]) && same_bits(ay.v[k], by.v[k])) ? 0 : 1;
  }
  std::printf("%zu nodes with slopes of %zu\n", valid, ax.v.size());
  EXPECT_GT(valid, 10000u);
  EXPECT_EQ(differ, 0u);
}

}  // namespace
}  // namespace pmd::reconstruction_detail
