// Uncertainty maps: are they honest? One wafer measured
// 20 times with fresh noise per capture (pre and post each, so that a
// stress repeat is a new pair): at every node the observed scatter over
// the repeats against the predicted 1-sigma maps; the median of that ratio
// must lie in [0.8, 1.25] for height, stress_x and stress_y
// (docs/accuracy.md "Uncertainty"). With the noise doubled, the predicted
// maps double.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <gtest/gtest.h>

#include "metrology/analysis/maps.hpp"
#include "metrology/analysis/stoney.hpp"
#include "pipeline/measure.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"

namespace pmd {
namespace {

struct Case {
  double diameter_mm;
  double read_noise_fs;
  double full_well_e;
};

sim::Scene scene_for(const Case& c, const sim::SurfacePtr& surface, std::uint64_t seed) {
  sim::Scene s = sim::default_scene(c.diameter_mm);
  s.surface = surface;
  s.render.read_noise_fs = c.read_noise_fs;
  s.render.full_well_e = c.full_well_e;
  s.render.seed = seed;
  return s;
}

Expected<MeasurementResult> measure(const Case& c, const sim::SurfacePtr& surface, std::uint64_t seed, IntegrationCache* cache) {
  const sim::Scene s = scene_for(c, surface, seed);
  PMD_TRY_ASSIGN(sim::RenderedSequence r, sim::render(s));
  std::vector<CapturedFrame> frames;
  for (std::size_t i = 0; i < r.frames.size(); ++i) frames.push_back({r.frames[i], &r.images[i]});
  ProcessOptions o;
  o.diameter_mm = c.diameter_mm;
  o.grid_mm = 0.5;
  o.curvature.window = 11;  // the default resolution, 5.5 mm
  o.seed_z_mm = surface->height(0, 0);
  return process_frames(frames, s.render.bit_depth, s.camera, s.screen, o, cache);
}

// Per node: the sample standard deviation over the repeats, and the RMS of
// the predicted sigmas; the median of their ratio over nodes with r <= R - 10 mm.
struct Honesty {
  double median_ratio = kNaN, median_predicted = kNaN;
  std::size_t nodes = 0;
};
Honesty honesty(const std::vector<Map>& values, const std::vector<Map>& sigmas, double radius_mm) {
  if (values.empty() || sigmas.size() != values.size()) return {};
  const Grid& g = values.front().grid;
  std::vector<double> ratios, predicted;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      if (std::hypot(g.x(i), g.y(j)) > radius_mm - 10.0) continue;
      const std::size_t k = g.index(i, j);
      double s = 0, s2 = 0, p2 = 0;
      bool ok = true;
      for (std::size_t r = 0; r < values.size() && ok; ++r) {
        const double v = values[r].v[k], p = sigmas[r].v[k];
        ok = std::isfinite(v) && std::isfinite(p) && p > 0;
        s += v;
        s2 += v * v;
        p2 += p * p;
      }
      if (!ok) continue;
      const double n = static_cast<double>(values.size());
      const double var = std::max(0.0, (s2 - s * s / n) / (n - 1));
      ratios.push_back(std::sqrt(var) / std::sqrt(p2 / n));
      predicted.push_back(std::sqrt(p2 / n));
    }
  Honesty h;
  h.nodes = ratios.size();
  if (ratios.empty()) return h;
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  h.median_ratio = median(ratios);
  h.median_predicted = median(predicted);
  return h;
}

struct Study {
  Honesty height, stress_x, stress_y;
};

Study repeat_study(const Case& c, int repeats) {
  auto M = biaxial_modulus_pa("si100");
  const StoneyInputs in{*M, 0.725, 620e-6};
  const double R_film_mm = (*M) * in.substrate_thickness_mm * in.substrate_thickness_mm / (6.0 * in.film_thickness_mm * 240e6);
  auto substrate = std::make_shared<sim::Biconic>();
  substrate->radius_x_mm = -150000.0;
  substrate->radius_y_mm = -220000.0;
  const sim::SurfacePtr pre = substrate;
  const sim::SurfacePtr post = std::make_shared<sim::Sum>(std::vector<sim::SurfacePtr>{pre, std::make_shared<sim::Sphere>(R_film_mm, 0.0)});
  IntegrationCache cache;
  std::vector<Map> h, hs, sx, sxs, sy, sys;
  for (int r = 0; r < repeats; ++r) {
    auto a = measure(c, pre, 1000 + 2 * r, &cache);
    auto b = measure(c, post, 1001 + 2 * r, &cache);
    EXPECT_TRUE(a.ok() && b.ok());
    if (!a.ok() || !b.ok()) return {};
    auto st = stoney_stress(a->curvature, b->curvature, in);
    EXPECT_TRUE(st.ok());
    if (!st.ok() || st->u.empty()) return {};
    h.push_back(b->height);
    hs.push_back(b->height_sigma);
    sx.push_back(st->sigma_x);
    sxs.push_back(st->u.x);
    sy.push_back(st->sigma_y);
    sys.push_back(st->u.y);
  }
  const double R = 0.5 * c.diameter_mm;
  return {honesty(h, hs, R), honesty(sx, sxs, R), honesty(sy, sys, R)};
}

void report(const char* name, const Study& s) {
  std::printf("%s: height ratio %.3f (median sigma %.4g um, %zu nodes); stress_x ratio %.3f (median sigma %.4g MPa); "
              "stress_y ratio %.3f (median sigma %.4g MPa)\n",
              name, s.height.median_ratio, s.height.median_predicted * 1e3, s.height.nodes, s.stress_x.median_ratio,
              s.stress_x.median_predicted * 1e-6, s.stress_y.median_ratio, s.stress_y.median_predicted * 1e-6);
}

void expect_honest(const Study& s) {
  for (const Honesty* h : {&s.height, &s.stress_x, &s.stress_y}) {
    EXPECT_GT(h->nodes, 1000u);
    EXPECT_GE(h->median_ratio, 0.8);
    EXPECT_LE(h->median_ratio, 1.25);
  }
}

// 0.3 % read noise on a 200 mm wafer (the noisy data of the stress tests).
TEST(Uncertainty, TheMapsPredictTheScatterOf20RepeatsAtReadNoise) {
  const Study s = repeat_study({200.0, 0.003, 0.0}, 20);
  report("200 mm, 0.3 % read noise", s);
  expect_honest(s);
}

// Photon noise (a signal-dependent sigma, as a real sensor has) with a
// little read noise, on the 300 mm rig of the simulated tool.
TEST(Uncertainty, TheMapsPredictTheScatterOf20RepeatsAtPhotonNoise) {
  const Study s = repeat_study({300.0, 0.0005, 20000.0}, 20);
  report("300 mm, photon noise (20 000 e-) and 0.05 % read noise", s);
  expect_honest(s);
}

// The predicted maps follow the noise: doubled noise, doubled sigma.
TEST(Uncertainty, DoubledNoiseDoublesTheMaps) {
  auto surface = std::make_shared<sim::Biconic>();
  surface->radius_x_mm = -150000.0;
  surface->radius_y_mm = -220000.0;
  IntegrationCache cache;
  auto a = measure({200.0, 0.003, 0.0}, surface, 7, &cache);
  auto b = measure({200.0, 0.006, 0.0}, surface, 7, &cache);
  ASSERT_TRUE(a.ok() && b.ok());
  for (const auto& [name, x, y] : {std::tuple<const char*, const Map*, const Map*>{"height", &a->height_sigma, &b->height_sigma},
                                   {"curvature_x", &a->curvature.u.kx, &b->curvature.u.kx},
                                   {"curvature_y", &a->curvature.u.ky, &b->curvature.u.ky}}) {
    const double ratio = map_median(*y) / map_median(*x);
    std::printf("%s: median sigma ratio at doubled noise %.3f\n", name, ratio);
    EXPECT_NEAR(ratio, 2.0, 0.1) << name;
  }
}

// The calibration's correlated term: what the summary says one sigma of
// each screen-pose parameter does to the mean curvatures is what
// processing the same frames with the screen moved by that much does.
TEST(Uncertainty, TheCalibrationTermIsWhatAMovedScreenDoesToTheCurvature) {
  auto surface = std::make_shared<sim::Sphere>(-40000.0, 0.0);
  const Case c{200.0, 0.0, 0.0};
  const sim::Scene s = scene_for(c, surface, 3);
  auto r = sim::render(s);
  ASSERT_TRUE(r.ok());
  std::vector<CapturedFrame> frames;
  for (std::size_t i = 0; i < r->frames.size(); ++i) frames.push_back({r->frames[i], &r->images[i]});
  ProcessOptions o;
  o.diameter_mm = c.diameter_mm;
  o.curvature.window = 11;
  o.seed_z_mm = surface->height(0, 0);
  o.screen_pose_sigma.rotation_deg = {0.02, 0.02, 0.02};
  o.screen_pose_sigma.translation_mm = {0.1, 0.1, 0.1};
  auto nominal = process_frames(frames, s.render.bit_depth, s.camera, s.screen, o);
  ASSERT_TRUE(nominal.ok()) << nominal.error().message();
  ASSERT_EQ(nominal->calibration_terms.size(), 6u);
  auto mean_of = [](const Map& m) { return map_stats(m).mean; };
  for (int p = 0; p < 6; ++p) {
    const CalibrationTerm& t = nominal->calibration_terms[static_cast<std::size_t>(p)];
    auto other = process_frames(frames, s.render.bit_depth, s.camera, move_screen(s.screen, p, t.sigma), o);
    ASSERT_TRUE(other.ok());
    const double dkx = mean_of(other->curvature.kx) - mean_of(nominal->curvature.kx);
    const double dky = mean_of(other->curvature.ky) - mean_of(nominal->curvature.ky);
    std::printf("%s +%g: mean Kx moves %.4g 1/m (term %.4g), Ky %.4g 1/m (term %.4g)\n", t.parameter.c_str(), t.sigma, dkx * 1e3,
                t.d_kx_per_mm * 1e3, dky * 1e3, t.d_ky_per_mm * 1e3);
    // Against the largest effect of any parameter: a parameter that hardly
    // matters need not be matched to its own last digit.
    double scale = 0;
    for (const CalibrationTerm& u : nominal->calibration_terms) scale = std::max({scale, std::abs(u.d_kx_per_mm), std::abs(u.d_ky_per_mm)});
    EXPECT_GT(scale, 0.0);
    EXPECT_NEAR(dkx, t.d_kx_per_mm, 0.2 * scale) << t.parameter;
    EXPECT_NEAR(dky, t.d_ky_per_mm, 0.2 * scale) << t.parameter;
  }
}

// Bad input: the sample and coarsening counts are refused by name.
TEST(Uncertainty, BadSampleCountsAreRefusedByName) {
  const Map sigma(Grid::centered(20.0, 0.5), 1e-6);
  IntegrationCache cache;
  for (int n : {0, 65}) {
    auto r = height_sigma(sigma, sigma, {}, &cache, n);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().field, "samples");
  }
  for (int c : {0, 4, 17}) {
    auto r = height_sigma(sigma, sigma, {}, &cache, 8, c);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().field, "coarsen");
  }
  ProcessOptions o;
  o.uncertainty_samples = -1;
  EXPECT_EQ(validate(o).error().field, "uncertainty_samples");
  o.uncertainty_samples = 8;
  o.uncertainty_coarsen = 2;
  EXPECT_EQ(validate(o).error().field, "uncertainty_coarsen");
}

}  // namespace
}  // namespace pmd
