#include "sim/trace.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "metrology/geometry/camera.hpp"
#include "sim/scene.hpp"
#include "sim_test_util.hpp"

namespace pmd::sim {
namespace {

TEST(Trace, ReflectionLaw) {
  Scene s = default_scene(300);
  s.surface = std::make_shared<Sum>(std::vector<SurfacePtr>{
      std::make_shared<Sphere>(-20000.0), std::make_shared<Plane>(0.0, 2e-3, -1e-3),
      std::make_shared<Gaussian>(0.05, 8.0, Eigen::Vector2d(20, 10))});
  int n = 0;
  for (int y = 5; y < s.camera.height; y += 53)
    for (int x = 7; x < s.camera.width; x += 59) {
      const auto p = trace_pixel(s, Eigen::Vector2d(x, y));
      if (!p) continue;
      ++n;
      const Eigen::Vector3d& d = p->incident_w;
      const Eigen::Vector3d& r = p->reflected_w;
      const Eigen::Vector3d& nn = p->normal_w;
      EXPECT_NEAR(nn.norm(), 1.0, 1e-14);
      EXPECT_NEAR(r.norm(), 1.0, 1e-14);
      EXPECT_GT(nn.z(), 0.0);
      EXPECT_LT(d.dot(nn), 0.0);
      EXPECT_NEAR(-d.dot(nn), r.dot(nn), 1e-13);        // equal angles with the normal
      EXPECT_NEAR(d.cross(nn).dot(r), 0.0, 1e-13);      // coplanar
      // Normal is perpendicular to the surface's tangent vectors.
      EXPECT_NEAR(nn.dot(Eigen::Vector3d(1, 0, p->slope.x())), 0.0, 1e-14);
      EXPECT_NEAR(nn.dot(Eigen::Vector3d(0, 1, p->slope.y())), 0.0, 1e-14);
      // The incident ray is the pixel's ray: the point projects onto the pixel.
      const Eigen::Vector2d back = project_world(s.camera, p->point_w);
      EXPECT_NEAR((back - p->pixel).norm(), 0.0, 1e-6);
    }
  EXPECT_GT(n, 200);
}

// For a flat mirror z = z0 the reflected ray is the continuation of the
// line from the mirrored camera centre through the surface point, so its
// screen hit is independent of the reflection formula.
TEST(Trace, FlatMirrorMatchesVirtualCamera) {
  for (bool sag : {false, true}) {
    Scene s = default_scene(300);
    const double z0 = 0.7;
    s.surface = std::make_shared<Plane>(z0);
    if (sag) {
      SagGrid g;
      g.nx = 5;
      g.ny = 4;
      g.du = 960;
      g.dv = 720;
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) g.z_mm.push_back(1.5 * std::sin(0.7 * i + 0.3 * j));
      s.screen.sag = g;
    }
    const Eigen::Vector3d C = s.camera.center_w();
    const Eigen::Vector3d C_virtual(C.x(), C.y(), 2 * z0 - C.z());
    int n = 0;
    for (int y = 3; y < s.camera.height; y += 71)
      for (int x = 2; x < s.camera.width; x += 83) {
        const auto p = trace_pixel(s, Eigen::Vector2d(x, y));
        if (!p || !p->on_panel) continue;
        ++n;
        const auto uv = intersect_screen(s.screen, s.camera.R_wc * C_virtual + s.camera.t_wc,
                                         s.camera.R_wc * (p->point_w - C_virtual).normalized());
        ASSERT_TRUE(uv.has_value());
        EXPECT_NEAR(p->uv.x(), uv->x(), 1e-7) << "sag=" << sag;
        EXPECT_NEAR(p->uv.y(), uv->y(), 1e-7) << "sag=" << sag;
        EXPECT_NEAR(p->point_w.z(), z0, 1e-9);
      }
    EXPECT_GT(n, 100);
  }
}

TEST(Trace, OffWaferPixelsSeeNothing) {
  const Scene s = default_scene(300);
  EXPECT_FALSE(trace_pixel(s, Eigen::Vector2d(0, 0)).has_value());  // image corner: the stage
  // The notch: the ray through the notch's middle does not see the wafer.
  const Eigen::Vector2d notch_px = project_world(s.camera, Eigen::Vector3d(0, -149.6, 0));
  EXPECT_FALSE(trace_pixel(s, notch_px).has_value());
  const Eigen::Vector2d rim_px = project_world(s.camera, Eigen::Vector3d(3.0, -149.6, 0));
  EXPECT_TRUE(trace_pixel(s, rim_px).has_value());
}

TEST(Trace, TraceAllMatchesTracePixelAndIgnoresThreadCount) {
  const Scene s = testing::small_scene(300, 8);
  const TruthMaps a = trace_all(s, 1), b = trace_all(s, 2);
  ASSERT_EQ(a.wafer_pixels, b.wafer_pixels);
  EXPECT_GT(a.wafer_pixels, 0);
  for (std::size_t i = 0; i < a.u.size(); ++i) {
    EXPECT_TRUE(a.u.data[i] == b.u.data[i] || (std::isnan(a.u.data[i]) && std::isnan(b.u.data[i])));
    EXPECT_TRUE(a.z.data[i] == b.z.data[i] || (std::isnan(a.z.data[i]) && std::isnan(b.z.data[i])));
  }
  for (int y = 0; y < s.camera.height; y += 7)
    for (int x = 0; x < s.camera.width; x += 5) {
      const auto p = trace_pixel(s, Eigen::Vector2d(x, y));
      ASSERT_EQ(p.has_value(), std::isfinite(a.x(x, y)));
      if (!p) continue;
      EXPECT_EQ(a.x(x, y), p->point_w.x());
      EXPECT_EQ(a.z(x, y), p->point_w.z());
      EXPECT_EQ(a.u(x, y), static_cast<float>(p->uv.x()));
      EXPECT_EQ(a.v(x, y), static_cast<float>(p->uv.y()));
    }
}

struct Coverage {
  double fraction = 0;
  int wafer = 0, panel = 0;
  double umin = 1e9, umax = -1e9, vmin = 1e9, vmax = -1e9;
};

Coverage coverage(const Scene& s) {
  const TruthMaps t = trace_all(s, 2);
  Coverage c;
  c.wafer = t.wafer_pixels;
  c.panel = t.panel_pixels;
  c.fraction = static_cast<double>(t.wafer_pixels) / static_cast<double>(t.u.size());
  for (std::size_t i = 0; i < t.u.size(); ++i) {
    if (!std::isfinite(t.u.data[i])) continue;
    c.umin = std::min(c.umin, static_cast<double>(t.u.data[i]));
    c.umax = std::max(c.umax, static_cast<double>(t.u.data[i]));
    c.vmin = std::min(c.vmin, static_cast<double>(t.v.data[i]));
    c.vmax = std::max(c.vmax, static_cast<double>(t.v.data[i]));
  }
  return c;
}

// The default rig sees the whole wafer with margin, and the reflection of a
// flat or +-200 um bowed wafer lands on the panel with margin.
TEST(DefaultRig, SeesWholeWaferAndEveryWaferPixelHitsThePanel) {
  for (double D : {300.0, 200.0}) {
    Scene s = default_scene(D);
    // Wafer rim inside the image with >= 40 px margin.
    double xmin = 1e9, xmax = -1e9, ymin = 1e9, ymax = -1e9;
    for (int k = 0; k < 720; ++k) {
      const double a = k * std::numbers::pi / 360.0;
      const Eigen::Vector2d px = project_world(s.camera, Eigen::Vector3d(0.5 * D * std::cos(a), 0.5 * D * std::sin(a), 0));
      xmin = std::min(xmin, px.x());
      xmax = std::max(xmax, px.x());
      ymin = std::min(ymin, px.y());
      ymax = std::max(ymax, px.y());
    }
    EXPECT_GT(std::min({xmin, ymin, s.camera.width - 1 - xmax, s.camera.height - 1 - ymax}), 40.0) << D;
    std::printf("[ rig ] %.0f mm wafer rim in image: x %.1f .. %.1f, y %.1f .. %.1f px\n", D, xmin, xmax, ymin, ymax);

    const double r = 0.5 * D, bow_mm = 0.2;
    for (double sign : {0.0, 1.0, -1.0}) {
      if (sign != 0) s.surface = std::make_shared<Sphere>(sign * r * r / (2 * bow_mm));
      const Coverage c = coverage(s);
      std::printf("[ rig ] %.0f mm, bow %+.0f um: wafer %d px (%.1f %% of the image), on panel %d; u %.1f .. %.1f, v %.1f .. %.1f\n",
                  D, sign * 200, c.wafer, 100 * c.fraction, c.panel, c.umin, c.umax, c.vmin, c.vmax);
      EXPECT_EQ(c.wafer, c.panel) << D << " mm, bow sign " << sign;
      EXPECT_GT(c.fraction, D == 300 ? 0.40 : 0.18);
      const double margin = std::min({c.umin, c.vmin, s.screen.width_px - 1 - c.umax, s.screen.height_px - 1 - c.vmax});
      EXPECT_GT(margin, 100.0) << D << " mm, bow sign " << sign;
    }
  }
}

}  // namespace
}  // namespace pmd::sim
