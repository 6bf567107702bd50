// Stress: pre and post simulations of a 200 mm Si(100) wafer,
// 725 um thick, with a 620 nm film at 240 MPa: centre sigma_x and sigma_y
// within 1 % of truth; standard deviation over 10 noisy repeats <= 1 MPa.
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "metrology/analysis/stoney.hpp"
#include "pipeline/measure.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"

namespace pmd {
namespace {

constexpr double kSigmaPa = 240e6, kTs = 0.725, kTf = 620e-6;  // Pa, mm, mm

Expected<MeasurementResult> measure(const sim::SurfacePtr& surface, std::uint64_t seed, IntegrationCache* cache) {
  sim::Scene s = sim::default_scene(200.0);
  s.surface = surface;
  s.render.read_noise_fs = 0.003;
  s.render.seed = seed;
  PMD_TRY_ASSIGN(sim::RenderedSequence r, sim::render(s));
  std::vector<CapturedFrame> frames;
  for (std::size_t i = 0; i < r.frames.size(); ++i) frames.push_back({r.frames[i], &r.images[i]});
  ProcessOptions o;
  o.diameter_mm = 200.0;
  o.grid_mm = 0.5;
  o.seed_z_mm = surface->height(0, 0);
  return process_frames(frames, s.render.bit_depth, s.camera, s.screen, o, cache);
}

TEST(Stress, StoneyOn200mmSi100) {
  auto M = biaxial_modulus_pa("si100");
  ASSERT_TRUE(M.ok());
  const StoneyInputs in{*M, kTs, kTf};
  // The film bends the wafer by delta kappa = 6 t_f sigma / (M t_s^2),
  // concave up for a tensile film: a sphere of that radius added to the
  // substrate's own (anisotropic, convex) bow and a die-scale bump.
  const double R_film_mm = (*M) * kTs * kTs / (6.0 * kTf * kSigmaPa);
  auto substrate = std::make_shared<sim::Biconic>();
  substrate->radius_x_mm = -150000.0;
  substrate->radius_y_mm = -220000.0;
  const sim::SurfacePtr pre = std::make_shared<sim::Sum>(std::vector<sim::SurfacePtr>{
      substrate, std::make_shared<sim::Gaussian>(0.001, 4.0, Eigen::Vector2d(30.0, -40.0))});
  const sim::SurfacePtr post =
      std::make_shared<sim::Sum>(std::vector<sim::SurfacePtr>{pre, std::make_shared<sim::Sphere>(R_film_mm, 0.0)});
  std::printf("film: R = %.2f m, delta kappa = %.5g 1/m\n", R_film_mm / 1000, 1000.0 / R_film_mm);

  IntegrationCache cache;
  std::vector<double> sx, sy;
  for (std::uint64_t rep = 0; rep < 10; ++rep) {
    auto a = measure(pre, 100 + 2 * rep, &cache);
    auto b = measure(post, 101 + 2 * rep, &cache);
    ASSERT_TRUE(a.ok() && b.ok());
    auto st = stoney_stress(a->curvature, b->curvature, in);
    ASSERT_TRUE(st.ok()) << st.error().message();
    auto sum = summarize_stress(*st);
    ASSERT_TRUE(sum.ok());
    sx.push_back(sum->stress_x_center_mpa);
    sy.push_back(sum->stress_y_center_mpa);
    std::printf("repeat %llu: centre sigma_x %.3f MPa, sigma_y %.3f MPa, mean over wafer %.3f MPa\n",
                static_cast<unsigned long long>(rep), sum->stress_x_center_mpa, sum->stress_y_center_mpa,
                sum->stress_mean_mpa);
    EXPECT_NEAR(sum->stress_x_center_mpa, 240.0, 2.4);
    EXPECT_NEAR(sum->stress_y_center_mpa, 240.0, 2.4);
  }
  auto stddev = [](const std::vector<double>& v) {
    double m = 0, s = 0;
    for (double x : v) m += x;
    m /= static_cast<double>(v.size());
    for (double x : v) s += (x - m) * (x - m);
    return std::sqrt(s / static_cast<double>(v.size() - 1));
  };
  std::printf("10 repeats: std sigma_x %.3f MPa, sigma_y %.3f MPa\n", stddev(sx), stddev(sy));
  EXPECT_LE(stddev(sx), 1.0);
  EXPECT_LE(stddev(sy), 1.0);
}

}  // namespace
}  // namespace pmd
