#include "sim/surface.hpp"

#include <cmath>
#include <memory>

#include <gtest/gtest.h>

#include "metrology/geometry/camera.hpp"
#include "sim/scene.hpp"

namespace pmd::sim {
namespace {

std::shared_ptr<Biconic> bow(double rx, double ry, double kx = 0, double ky = 0, double angle = 0) {
  auto b = std::make_shared<Biconic>();
  b->radius_x_mm = rx;
  b->radius_y_mm = ry;
  b->conic_x = kx;
  b->conic_y = ky;
  b->angle_deg = angle;
  b->apex_z_mm = 0.3;
  b->center_mm = {4, -7};
  return b;
}

std::shared_ptr<Polynomial> freeform() {
  auto p = std::make_shared<Polynomial>();
  p->norm_radius_mm = 150;
  p->terms = {{0, 0, 0.05}, {2, 0, 0.12}, {0, 2, -0.08}, {1, 1, 0.04}, {3, 0, 0.02}, {2, 2, -0.015}, {1, 3, 0.01}};
  return p;
}

SurfacePtr bumps() {
  return std::make_shared<Sum>(std::vector<SurfacePtr>{
      std::make_shared<Plane>(0.1, 2e-4, -1e-4),
      std::make_shared<Gaussian>(0.02, 4.0, Eigen::Vector2d(30, -20)),
      std::make_shared<Gaussian>(-0.01, 6.0, Eigen::Vector2d(-60, 45)),
      std::make_shared<Gaussian>(0.005, 1.5, Eigen::Vector2d(0, 0))});
}

SurfacePtr saddle() {
  auto s = std::make_shared<Saddle>();
  s->radius_mm = 30000;
  s->angle_deg = 30;
  s->apex_z_mm = -0.05;
  return s;
}

SurfacePtr height_map() {
  // A bowl sampled on a 5 mm grid (so Catmull-Rom is exercised with real
  // curvature), covering a 300 mm wafer.
  const Grid g = Grid::centered(320, 5.0);
  Map m(g);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) m(i, j) = 1e-5 * g.x(i) * g.x(i) - 4e-6 * g.y(j) * g.y(j) + 1e-4 * g.x(i);
  return std::make_shared<HeightMap>(m);
}

struct Named {
  const char* name;
  SurfacePtr s;
};

std::vector<Named> all_surfaces() {
  return {{"plane", std::make_shared<Plane>(0.2, 1e-3, -2e-3)},
          {"sphere+", std::make_shared<Sphere>(5000.0, 0.1, Eigen::Vector2d(3, 5))},
          {"sphere-", std::make_shared<Sphere>(-8000.0, -0.2)},
          {"biconic", bow(20000, -35000)},
          {"biconic conic rotated", bow(12000, 25000, -0.5, 1.5, 35)},
          {"toroid flat y", bow(15000, 0)},
          {"saddle", saddle()},
          {"freeform", freeform()},
          {"bumps", bumps()},
          {"map", height_map()}};
}

TEST(Surface, GradientMatchesFiniteDifferences) {
  const double h = 1e-4;
  for (const auto& [name, s] : all_surfaces())
    for (double x : {-120.0, -31.3, 0.0, 17.9, 29.0, 110.0})
      for (double y : {-140.0, -21.0, 0.0, 44.4, 101.0}) {
        const Eigen::Vector2d g = s->gradient(x, y);
        const double gx = (s->height(x + h, y) - s->height(x - h, y)) / (2 * h);
        const double gy = (s->height(x, y + h) - s->height(x, y - h)) / (2 * h);
        EXPECT_NEAR(g.x(), gx, 1e-7) << name << " at " << x << "," << y;
        EXPECT_NEAR(g.y(), gy, 1e-7) << name << " at " << x << "," << y;
      }
}

TEST(Surface, SphereSignConvention) {
  const Sphere bowl(1000.0), dome(-1000.0);
  EXPECT_GT(bowl.height(100, 0), 0.0);  // concave up: edge above the centre
  EXPECT_LT(dome.height(100, 0), 0.0);
  EXPECT_NEAR(bowl.height(100, 0), 1000.0 - std::sqrt(1000.0 * 1000.0 - 100.0 * 100.0), 1e-12);
  EXPECT_NEAR(dome.height(0, 100), -(1000.0 - std::sqrt(1000.0 * 1000.0 - 100.0 * 100.0)), 1e-12);
  EXPECT_FALSE(std::isfinite(bowl.height(1001, 0)));
  // A biconic with equal radii and no conic is the same sphere.
  const auto b = bow(1000, 1000);
  b->apex_z_mm = 0;
  b->center_mm = {0, 0};
  EXPECT_NEAR(b->height(60, -70), bowl.height(60, -70), 1e-12);
}

TEST(Surface, SaddleAndBiconicShapes) {
  Saddle s;
  s.radius_mm = 1000;
  EXPECT_NEAR(s.height(10, 0), 0.05, 1e-15);
  EXPECT_NEAR(s.height(0, 10), -0.05, 1e-15);
  s.angle_deg = 90;  // axes swapped
  EXPECT_NEAR(s.height(10, 0), -0.05, 1e-12);
  // Parabolic biconic (conic -1) is exactly x^2/(2R).
  const auto b = bow(2000, 0, -1.0);
  b->apex_z_mm = 0;
  b->center_mm = {0, 0};
  EXPECT_NEAR(b->height(100, 55), 100.0 * 100.0 / 4000.0, 1e-12);
}

TEST(Surface, HeightMapIsC1AndInterpolatesNodes) {
  const SurfacePtr s = height_map();
  const auto& m = dynamic_cast<const HeightMap&>(*s).map;
  for (int i : {3, 17, 32}) {
    for (int j : {5, 20}) {
      EXPECT_NEAR(s->height(m.grid.x(i), m.grid.y(j)), m(i, j), 1e-15);
      // Slopes continuous across the cell boundary at node (i, j).
      const double x = m.grid.x(i), y = m.grid.y(j) + 1.7;
      const Eigen::Vector2d a = s->gradient(x - 1e-9, y), b = s->gradient(x + 1e-9, y);
      EXPECT_NEAR(a.x(), b.x(), 1e-9);
      EXPECT_NEAR(a.y(), b.y(), 1e-9);
    }
  }
  // The sampled quadratic is reproduced closely between nodes.
  const double x = 12.3, y = -45.6;
  EXPECT_NEAR(s->height(x, y), 1e-5 * x * x - 4e-6 * y * y + 1e-4 * x, 2e-6);
  EXPECT_NEAR(s->gradient(x, y).x(), 2e-5 * x + 1e-4, 2e-6);
}

// Rays from the default camera through a grid of pixels meet each surface
// to <= 1e-9 mm, checked independently from the returned t.
TEST(Surface, RayIntersectionConvergesTo1nm) {
  const Scene scene = default_scene(300);
  const Eigen::Vector3d o = scene.camera.center_w();
  for (const auto& [name, s] : all_surfaces()) {
    int hits = 0, max_it = 0;
    for (int y = 0; y < scene.camera.height; y += 61)
      for (int x = 0; x < scene.camera.width; x += 67) {
        const Eigen::Vector3d d = pixel_ray_world(scene.camera, Eigen::Vector2d(x, y));
        const auto hit = intersect_surface(*s, o, d);
        ASSERT_TRUE(hit.has_value()) << name << " pixel " << x << "," << y;
        const Eigen::Vector3d p = o + hit->t * d;
        EXPECT_LE(std::abs(p.z() - s->height(p.x(), p.y())), 1e-9) << name;
        EXPECT_LE(hit->residual_mm, 1e-9) << name;
        EXPECT_NEAR((hit->point - p).norm(), 0.0, 1e-12) << name;
        max_it = std::max(max_it, hit->iterations);
        ++hits;
      }
    EXPECT_GT(hits, 400) << name;
    EXPECT_LE(max_it, 12) << name;
  }
}

TEST(Surface, IntersectionRejectsUpwardRays) {
  const Plane p(0.0);
  EXPECT_FALSE(intersect_surface(p, {0, 0, 100}, {0, 0, 1}).has_value());
  EXPECT_FALSE(intersect_surface(p, {0, 0, 100}, {1, 0, 0}).has_value());
  const auto hit = intersect_surface(p, {0, 0, 100}, Eigen::Vector3d(0.1, 0, -1).normalized());
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->point.x(), 10.0, 1e-12);
}

TEST(Wafer, OutlineAndNotch) {
  WaferOutline w;  // 300 mm, 1 mm deep 90 deg notch at -y
  EXPECT_TRUE(w.contains(0, 0));
  EXPECT_TRUE(w.contains(149.9, 0));
  EXPECT_FALSE(w.contains(150.1, 0));
  EXPECT_TRUE(w.contains(0, 149.9));     // no notch at +y
  EXPECT_FALSE(w.contains(0, -149.5));   // inside the V
  EXPECT_TRUE(w.contains(0, -148.9));    // above the apex
  EXPECT_FALSE(w.contains(0.4, -149.5)); // V half-width 0.5 at 0.5 below the apex
  EXPECT_TRUE(w.contains(0.8, -149.5));
  w.notch = false;
  EXPECT_TRUE(w.contains(0, -149.5));
  EXPECT_TRUE(w.in_quality_area(0, 146.9));
  EXPECT_FALSE(w.in_quality_area(0, 147.1));  // 3 mm edge exclusion
}

}  // namespace
}  // namespace pmd::sim
