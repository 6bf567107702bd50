#include "sim/render.hpp"

#include <cmath>
#include <cstdio>
#include <numbers>

#include <gtest/gtest.h>

#include "metrology/fringe/pattern.hpp"
#include "sim/trace.hpp"
#include "sim_test_util.hpp"

namespace pmd::sim {
namespace {

using testing::decode_phase;
using testing::small_scene;
using testing::two_period_sequence;
using testing::wrap_pi;

// Panel luminance at screen coordinate a along the frame's axis, computed
// from the 8-bit profile the pattern generator sends.
double panel_luminance(const Scene& s, const FringeFrame& f, const std::vector<std::uint8_t>& codes, double a) {
  const int extent = f.axis == Axis::kU ? s.screen.width_px : s.screen.height_px;
  const double c = std::clamp(a, 0.0, extent - 1.0);
  const int i = std::min(static_cast<int>(std::floor(c)), extent - 2);
  const double t = c - i;
  auto L = [&](int k) { return std::pow(codes[static_cast<std::size_t>(k)] / 255.0, s.render.panel_gamma); };
  return (1 - t) * L(i) + t * L(i + 1);
}

Scene bowed_small_scene() {
  Scene s = small_scene(300, 4);
  auto b = std::make_shared<Biconic>();
  b->radius_x_mm = 60000;
  b->radius_y_mm = -90000;
  s.surface = b;
  return s;
}

TEST(Render, NoiseFreeCountsFollowTheAnalyticFormula) {
  for (int bits : {12, 10, 8}) {
    Scene s = bowed_small_scene();
    s.render.bit_depth = bits;
    s.render.dark_level_fs = 0.02;
    s.render.stage_level_fs = 0.05;
    s.render.exposure = 0.8;
    s.reflectance = 0.9;
    s.sequence = two_period_sequence(32, 4);
    const auto out = render(s, 2);
    ASSERT_TRUE(out.ok()) << out.error().message();
    ASSERT_EQ(out->images.size(), 16u);
    const double maxc = (1 << bits) - 1;
    int checked = 0;
    for (std::size_t k = 0; k < out->frames.size(); ++k) {
      const FringeFrame& f = out->frames[k];
      const auto& img = out->images[k];
      const auto codes = pattern_profile(f, f.axis == Axis::kU ? s.screen.width_px : s.screen.height_px, s.render.precomp_gamma);
      EXPECT_EQ(img(0, 0), std::lround((0.02 + 0.05) * maxc));  // stage
      for (int y = 1; y < s.camera.height; y += 13)
        for (int x = 2; x < s.camera.width; x += 11) {
          const auto p = trace_pixel(s, Eigen::Vector2d(x, y));
          if (!p || !p->on_panel) continue;
          const double a = f.axis == Axis::kU ? p->uv.x() : p->uv.y();
          const double signal = 0.02 + 0.8 * 0.9 * panel_luminance(s, f, codes, a);
          EXPECT_NEAR(img(x, y), signal * maxc, 0.5 + 1e-4 * maxc) << "bits " << bits << " frame " << k;
          // And close to the ideal (unquantized panel) fringe.
          EXPECT_NEAR(img(x, y) / maxc, 0.02 + 0.72 * f.value(a), 0.01);
          ++checked;
        }
    }
    EXPECT_GT(checked, 1000);
  }
}

TEST(Render, PixelsWhoseReflectionMissesThePanelAreDark) {
  Scene s = small_scene(300, 4);
  s.surface = std::make_shared<Plane>(0.0, 0.0, 0.4);  // tilted: part of the reflection beside the panel
  s.render.dark_level_fs = 0.01;
  s.render.stage_level_fs = 0.03;
  s.sequence = two_period_sequence(64, 4);
  const auto out = render(s, 2);
  ASSERT_TRUE(out.ok());
  const TruthMaps t = trace_all(s);
  const auto r = Renderer::create(s);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->lit_pixels(), static_cast<std::size_t>(t.panel_pixels));
  ASSERT_GT(t.panel_pixels, 1000);
  ASSERT_GT(t.wafer_pixels, t.panel_pixels + 1000);
  int dark = 0;
  for (int y = 0; y < s.camera.height; ++y)
    for (int x = 0; x < s.camera.width; ++x) {
      const bool wafer = std::isfinite(t.x(x, y)), lit = std::isfinite(t.u(x, y));
      const long expected_unlit = std::lround((wafer ? 0.01 : 0.04) * 4095);
      if (!lit) {
        ++dark;
        EXPECT_EQ(out->images[0](x, y), expected_unlit) << x << "," << y;
      } else {
        EXPECT_GT(out->images[0](x, y), expected_unlit + 100) << x << "," << y;
      }
    }
  EXPECT_GT(dark, 1000);
}

TEST(Render, ScatteringPatchesShowTheDiffuseLevel) {
  Scene s = small_scene(300, 4);
  s.render.stage_level_fs = 0.03;
  s.sequence = two_period_sequence(64, 4);
  s.scattering = {{-20.0, -10.0, 10.0, 30.0}, {60.0, 60.0, 70.0, 75.0}};
  const auto out = render(s, 2);
  ASSERT_TRUE(out.ok());
  const TruthMaps t = trace_all(s);
  const long diffuse = std::lround(0.03 * 4095);
  int patch = 0;
  for (int y = 0; y < s.camera.height; ++y)
    for (int x = 0; x < s.camera.width; ++x) {
      if (!std::isfinite(t.x(x, y)) || !scatters(s, t.x(x, y), t.y(x, y))) continue;
      ++patch;
      EXPECT_FALSE(std::isfinite(t.u(x, y))) << x << "," << y;
      for (std::size_t k = 0; k < out->images.size(); ++k) EXPECT_EQ(out->images[k](x, y), diffuse) << x << "," << y;
    }
  // 30 x 40 + 10 x 15 mm at about 1 mm per pixel of this binned camera.
  EXPECT_GT(patch, 1000);
  EXPECT_EQ(t.panel_pixels + patch, t.wafer_pixels);
}

TEST(Render, SaturationClipsAtMaxCount) {
  Scene s = small_scene(300, 4);
  s.render.exposure = 3.0;
  s.sequence = two_period_sequence(64, 4);
  s.render.read_noise_fs = 0.01;
  const auto out = render(s, 2);
  ASSERT_TRUE(out.ok());
  std::uint16_t mx = 0;
  std::size_t at_max = 0;
  for (auto c : out->images[0].data) {
    mx = std::max(mx, c);
    at_max += c == 4095;
  }
  EXPECT_EQ(mx, 4095);
  EXPECT_GT(at_max, 1000u);
}

TEST(Render, BlurSpreadsAnEdgeButKeepsFlatRegions) {
  Scene s = small_scene(300, 4);
  s.sequence = two_period_sequence(64, 4);
  const auto sharp = render(s, 2);
  s.render.blur_sigma_px = 1.5;
  const auto blurred = render(s, 2);
  ASSERT_TRUE(sharp.ok() && blurred.ok());
  // Far inside the wafer on the coarse frame (nearly flat) nothing changes much;
  // near the rim the edge is spread over several pixels.
  const auto& a = sharp->images[0];
  const auto& b = blurred->images[0];
  const int cx = s.camera.width / 2, cy = s.camera.height / 2;
  EXPECT_NEAR(a(cx, cy), b(cx, cy), 2);
  const TruthMaps t = trace_all(s);
  int row_edge = -1;
  for (int x = 1; x < s.camera.width; ++x)
    if (!std::isfinite(t.x(x - 1, cy)) && std::isfinite(t.x(x, cy))) {
      row_edge = x;
      break;
    }
  ASSERT_GT(row_edge, 2);
  EXPECT_GT(b(row_edge - 1, cy), a(row_edge - 1, cy) + 50);  // light spilled onto the stage
  EXPECT_LT(b(row_edge, cy), a(row_edge, cy) - 50);
}

Scene noisy_scene(std::uint64_t seed) {
  Scene s = small_scene(300, 4);
  s.sequence = two_period_sequence(64, 4);
  s.render.blur_sigma_px = 0.8;
  s.render.read_noise_fs = 0.01;
  s.render.full_well_e = 10000;
  s.render.seed = seed;
  return s;
}

TEST(Render, DeterministicForASeedAndThreadCount) {
  const auto a = render(noisy_scene(7), 2), b = render(noisy_scene(7), 2), c = render(noisy_scene(8), 2),
             d = render(noisy_scene(7), 1);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok() && d.ok());
  ASSERT_EQ(a->images.size(), 16u);
  for (std::size_t k = 0; k < a->images.size(); ++k) {
    EXPECT_EQ(a->images[k].data, b->images[k].data) << k;
    EXPECT_EQ(a->images[k].data, d->images[k].data) << k;
    EXPECT_NE(a->images[k].data, c->images[k].data) << k;
  }
  // Frames differ from each other (each has its own noise).
  EXPECT_NE(a->images[0].data, a->images[4].data);
  // A single frame rendered on its own is the same as in the sequence.
  const auto r = Renderer::create(noisy_scene(7), 1);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->render_frame(a->frames[5], 5).data, a->images[5].data);
}

// Standard deviation of (noisy - noise-free) counts against the model.
struct NoiseStats {
  double measured_var = 0, expected_var = 0;
  std::size_t n = 0;
};

NoiseStats noise_stats(const Scene& clean, const Scene& noisy) {
  const auto a = render(clean, 2), b = render(noisy, 2);
  EXPECT_TRUE(a.ok() && b.ok());
  NoiseStats st;
  const double maxc = (1 << clean.render.bit_depth) - 1;
  const double fw = noisy.render.full_well_e, rn = noisy.render.read_noise_fs;
  for (std::size_t k = 0; k < a->images.size(); ++k)
    for (std::size_t i = 0; i < a->images[k].size(); ++i) {
      const double c0 = a->images[k].data[i], c1 = b->images[k].data[i];
      if (c0 < 0.05 * maxc || c0 > 0.9 * maxc) continue;  // away from clipping
      const double s = c0 / maxc - clean.render.dark_level_fs;
      st.measured_var += (c1 - c0) * (c1 - c0);
      st.expected_var += (rn * rn + (fw > 0 ? s / fw : 0.0)) * maxc * maxc;
      ++st.n;
    }
  return st;
}

TEST(Render, ReadNoiseHasTheRequestedSigma) {
  Scene clean = small_scene(300, 4);
  clean.sequence = two_period_sequence(64, 4);
  clean.render.stage_level_fs = 0.2;  // stage pixels count too
  Scene noisy = clean;
  noisy.render.read_noise_fs = 0.003;  // 0.3 % of full scale = 12.3 counts at 12 bit
  const NoiseStats st = noise_stats(clean, noisy);
  ASSERT_GT(st.n, 500000u);
  const double ratio = std::sqrt(st.measured_var / st.expected_var);
  std::printf("[ noise ] read noise: measured sigma %.3f counts, requested %.3f (%zu samples)\n",
              std::sqrt(st.measured_var / static_cast<double>(st.n)), 0.003 * 4095, st.n);
  EXPECT_NEAR(ratio, 1.0, 0.02) << "sigma measured " << std::sqrt(st.measured_var / static_cast<double>(st.n)) << " counts";
}

TEST(Render, PhotonNoiseFollowsTheSignal) {
  Scene clean = small_scene(300, 4);
  clean.sequence = two_period_sequence(64, 4);
  clean.render.dark_level_fs = 0.01;
  Scene noisy = clean;
  noisy.render.full_well_e = 8000;
  const NoiseStats st = noise_stats(clean, noisy);
  ASSERT_GT(st.n, 100000u);
  EXPECT_NEAR(std::sqrt(st.measured_var / st.expected_var), 1.0, 0.03);
}

// Section 6.3: a rear reflection of relative modulation m = M2/M1 that
// lands dphi = 2 pi (u2 - u) / T further along the pattern shifts the
// decoded phase by delta = atan(m sin dphi / (1 + m cos dphi)) (eq. 21),
// i.e. dphi / 2 for M1 = M2; dphi stays below eq. 19's bound 4 pi h / (T p).
struct ParasiticResult {
  double max_err = 0, max_shift = 0, max_dphi = 0;
  int n = 0;
};

ParasiticResult parasitic_shift(double h_mm, double m, double T) {
  Scene s = small_scene(300, 4);
  s.sequence = two_period_sequence(T, 8);
  s.render.exposure = 0.4;  // room for two reflections
  Scene with = s;
  with.rear = RearReflection{h_mm, 1.5, m};
  const auto a = render(s, 2), b = render(with, 2);
  EXPECT_TRUE(a.ok() && b.ok());
  // Frames 24..31: axis v, period T. The rig lies in the x-z plane, so the
  // rear ray is displaced (in the plane of incidence) mostly along v.
  EXPECT_EQ(a->frames[24].period_px, T);
  EXPECT_EQ(a->frames[24].axis, Axis::kV);
  ParasiticResult r;
  const double p = s.screen.pitch_v_mm;
  const double bound = 4 * std::numbers::pi * h_mm / (T * p);
  for (int y = 2; y < s.camera.height; y += 3)
    for (int x = 2; x < s.camera.width; x += 3) {
      const auto t = trace_pixel(with, Eigen::Vector2d(x, y));
      if (!t || !t->on_panel || !t->has_rear || !t->rear_on_panel) continue;
      std::vector<double> I0, I1;
      for (int k = 24; k < 32; ++k) {
        I0.push_back(a->images[static_cast<std::size_t>(k)](x, y));
        I1.push_back(b->images[static_cast<std::size_t>(k)](x, y));
      }
      const double shift = wrap_pi(decode_phase(I1) - decode_phase(I0));
      const double dphi = 2 * std::numbers::pi * (t->uv_rear.y() - t->uv.y()) / T;
      const double expected = std::atan2(m * std::sin(dphi), 1 + m * std::cos(dphi));
      EXPECT_LE(std::abs(dphi), bound);
      r.max_err = std::max(r.max_err, std::abs(shift - expected));
      r.max_shift = std::max(r.max_shift, std::abs(shift));
      r.max_dphi = std::max(r.max_dphi, std::abs(dphi));
      // Bounded by the library's eq. 19/21 worst case.
      EXPECT_LE(std::abs(shift), parasitic_phase_error_rad(h_mm, T, p, m) + 0.01);
      ++r.n;
    }
  std::printf("[ rear ] h %.3f mm, M2/M1 %.2f, T %.0f px: %d px, max |dphi| %.4f rad (eq. 19 bound %.4f), max |shift| %.4f rad, max |shift - eq. 21| %.5f rad\n",
              h_mm, m, T, r.n, r.max_dphi, bound, r.max_shift, r.max_err);
  return r;
}

TEST(Render, RearReflectionShiftsThePhaseAsEq21) {
  // 5 mm layer, n = 1.5, M2 = M1, 64 px period: dphi about 1 rad.
  const ParasiticResult equal = parasitic_shift(5.0, 1.0, 64);
  ASSERT_GT(equal.n, 5000);
  EXPECT_GT(equal.max_dphi, 0.8);
  EXPECT_LT(equal.max_err, 0.01);  // shift = dphi / 2
  EXPECT_GT(equal.max_shift, 0.4);
  const ParasiticResult half = parasitic_shift(5.0, 0.5, 64);
  EXPECT_LT(half.max_err, 0.01);
  // A sub-micron film at 32 px: the paper's negligible case.
  const ParasiticResult thin = parasitic_shift(0.001, 1.0, 32);
  EXPECT_LT(thin.max_shift, 2e-3);
}

TEST(Render, ProfileAndPanelRenderingAgree) {
  const Scene s = small_scene(300, 4);
  const auto r = Renderer::create(s);
  ASSERT_TRUE(r.ok());
  const FringeFrame f{Axis::kV, 300.0, 3, 8, 0.5, 0.45};
  const auto panel = pattern_image(f, s.screen.width_px, s.screen.height_px, s.render.precomp_gamma);
  const auto prof = pattern_profile(f, s.screen.height_px, s.render.precomp_gamma);
  const auto a = r->render_panel(panel, 3);
  const auto b = r->render_profile(Axis::kV, prof, 3);
  ASSERT_TRUE(a.ok() && b.ok());
  const auto c = r->render_frame(f, 3);
  EXPECT_EQ(b->data, c.data);
  int maxdiff = 0;
  for (std::size_t i = 0; i < a->size(); ++i) maxdiff = std::max(maxdiff, std::abs(static_cast<int>(a->data[i]) - static_cast<int>(b->data[i])));
  EXPECT_LE(maxdiff, 1);
  EXPECT_FALSE(r->render_profile(Axis::kU, prof, 0).ok());  // wrong length
}

TEST(Render, RejectsInvalidScenes) {
  Scene s = small_scene();
  s.render.bit_depth = 14;
  const auto r = render(s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "render.bit_depth");
  EXPECT_FALSE(render(small_scene(), 0).ok());
}

}  // namespace
}  // namespace pmd::sim
