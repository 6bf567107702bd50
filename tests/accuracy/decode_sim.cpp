// Decoding on simulated frames against the simulator's true screen
// coordinates: noise-free 12-bit RMS <= 0.01 screen px; with
// Gaussian intensity noise of 0.3 % of full scale, RMS within 25 % of the
// propagated sqrt(2/N) sigma / B, and no unwrapping error in the mask.
#include <cmath>
#include <map>
#include <cstdio>
#include <numbers>

#include <gtest/gtest.h>

#include "metrology/fringe/decode.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

namespace pmd {
namespace {

sim::Scene bowed_wafer(double read_noise_fs) {
  sim::Scene s = sim::default_scene(300.0);
  // 80 um of anisotropic bow and a die-scale bump: curved phase fields.
  auto bow = std::make_shared<sim::Biconic>();
  bow->radius_x_mm = 140000.0;
  bow->radius_y_mm = 200000.0;
  s.surface = std::make_shared<sim::Sum>(std::vector<sim::SurfacePtr>{
      bow, std::make_shared<sim::Gaussian>(0.002, 8.0, Eigen::Vector2d(40.0, -30.0))});
  s.render.read_noise_fs = read_noise_fs;
  s.render.seed = 11;
  return s;
}

std::vector<CapturedFrame> captured(const sim::RenderedSequence& r) {
  std::vector<CapturedFrame> c;
  for (std::size_t i = 0; i < r.frames.size(); ++i) c.push_back({r.frames[i], &r.images[i]});
  return c;
}

struct Stats {
  double rms_u = 0, rms_v = 0, max_abs = 0;
  std::size_t n = 0;
};

Stats compare(const DecodeResult& d, const sim::TruthMaps& t) {
  Stats s;
  double su = 0, sv = 0;
  for (std::size_t p = 0; p < d.u.size(); ++p) {
    if (d.reject.data[p]) continue;
    const double eu = d.u.data[p] - t.u.data[p], ev = d.v.data[p] - t.v.data[p];
    if (!std::isfinite(eu) || !std::isfinite(ev)) {
      ADD_FAILURE() << "valid decoded pixel without truth at " << p;
      continue;
    }
    su += eu * eu;
    sv += ev * ev;
    s.max_abs = std::max({s.max_abs, std::abs(eu), std::abs(ev)});
    ++s.n;
  }
  s.rms_u = std::sqrt(su / static_cast<double>(s.n));
  s.rms_v = std::sqrt(sv / static_cast<double>(s.n));
  return s;
}

TEST(DecodeOnSimulation, NoiseFree12BitWithinOneHundredthPixel) {
  const sim::Scene scene = bowed_wafer(0.0);
  auto rendered = sim::render(scene);
  ASSERT_TRUE(rendered.ok()) << rendered.error().message();
  const auto frames = captured(*rendered);
  auto d = decode(frames, 12, scene.screen.width_px, scene.screen.height_px);
  ASSERT_TRUE(d.ok()) << d.error().message();
  const sim::TruthMaps truth = sim::trace_all(scene);
  const Stats s = compare(*d, truth);
  std::printf("noise-free 12-bit: %zu valid pixels of %d on the wafer, RMS u %.5f v %.5f px, max %.4f px\n", s.n,
              truth.panel_pixels, s.rms_u, s.rms_v, s.max_abs);
  EXPECT_GT(static_cast<double>(s.n), 0.9 * truth.panel_pixels);
  EXPECT_LE(s.rms_u, 0.01);
  EXPECT_LE(s.rms_v, 0.01);
  EXPECT_EQ(d->stats.order_errors, 0u);
}

TEST(DecodeOnSimulation, NoiseMatchesTheory) {
  const double sigma_fs = 0.003;
  const sim::Scene clean = bowed_wafer(0.0), noisy = bowed_wafer(sigma_fs);
  auto r_clean = sim::render(clean);
  auto r_noisy = sim::render(noisy);
  ASSERT_TRUE(r_clean.ok() && r_noisy.ok());
  const auto f_noisy = captured(*r_noisy);
  auto d = decode(f_noisy, 12, noisy.screen.width_px, noisy.screen.height_px);
  ASSERT_TRUE(d.ok()) << d.error().message();
  const sim::TruthMaps truth = sim::trace_all(noisy);
  const Stats s = compare(*d, truth);

  // Theory per pixel from the noise-free modulation B_k of every period:
  // sigma_k = T_k / (2 pi) * sqrt(2/N) * sigma / B_k, fused over periods.
  const double sigma = sigma_fs * 4095.0;
  std::map<std::pair<char, double>, std::vector<const Image<std::uint16_t>*>> groups;
  for (std::size_t i = 0; i < r_clean->frames.size(); ++i) {
    const FringeFrame& f = r_clean->frames[i];
    auto& g = groups[{to_char(f.axis), f.period_px}];
    g.resize(static_cast<std::size_t>(f.steps));
    g[static_cast<std::size_t>(f.step)] = &r_clean->images[i];
  }
  std::vector<double> info_u(d->u.size(), 0.0), info_v(d->u.size(), 0.0);
  for (const auto& [key, frames] : groups) {
    const PhaseMap pm = decode_phase(frames, 4095);
    const double N = static_cast<double>(frames.size());
    for (std::size_t p = 0; p < pm.modulation.size(); ++p) {
      const double sk = key.second / (2 * std::numbers::pi) * std::sqrt(2.0 / N) * sigma / pm.modulation.data[p];
      (key.first == 'u' ? info_u : info_v)[p] += 1.0 / (sk * sk);
    }
  }
  double tu = 0, tv = 0;
  for (std::size_t p = 0; p < d->u.size(); ++p) {
    if (d->reject.data[p]) continue;
    tu += 1.0 / info_u[p];
    tv += 1.0 / info_v[p];
  }
  const double theory_u = std::sqrt(tu / static_cast<double>(s.n)), theory_v = std::sqrt(tv / static_cast<double>(s.n));
  std::printf("0.3%% noise: RMS u %.5f (theory %.5f) v %.5f (theory %.5f) px, max %.4f px, order errors %zu\n", s.rms_u,
              theory_u, s.rms_v, theory_v, s.max_abs, d->stats.order_errors);
  EXPECT_NEAR(s.rms_u, theory_u, 0.25 * theory_u);
  EXPECT_NEAR(s.rms_v, theory_v, 0.25 * theory_v);
  // No unwrapping error inside the mask: one would be a whole finest period.
  EXPECT_LT(s.max_abs, 0.25 * 32.0);
  // The reported per-pixel uncertainty agrees with the observed scatter.
  double rep = 0;
  for (std::size_t p = 0; p < d->u.size(); ++p)
    if (!d->reject.data[p]) rep += d->sigma_u.data[p] * d->sigma_u.data[p];
  const double reported_u = std::sqrt(rep / static_cast<double>(s.n));
  EXPECT_NEAR(reported_u, s.rms_u, 0.25 * s.rms_u);
}

}  // namespace
}  // namespace pmd
