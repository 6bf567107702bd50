#include "metrology/fringe/decode.hpp"
#include "metrology/fringe/decode_kernels.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <random>
#include <thread>

#include <gtest/gtest.h>

namespace pmd {
namespace {

constexpr int kW = 64, kH = 48;
constexpr int kScreenW = 3840, kScreenH = 2160;

// Each camera pixel looks at a known screen point; intensities follow the
// fringe model exactly (16-bit, so quantization is negligible).
double true_u(int x, int y) { return 100.0 + 57.3 * x + 3.1 * y; }
double true_v(int x, int y) { return 80.0 + 2.2 * x + 41.7 * y; }

struct Sequence {
  std::vector<FringeFrame> shown;
  std::vector<Image<std::uint16_t>> images;
  std::vector<CapturedFrame> captured() const {
    std::vector<CapturedFrame> c;
    for (std::size_t i = 0; i < shown.size(); ++i) c.push_back({shown[i], &images[i]});
    return c;
  }
};

Sequence make_sequence(const FringeSequence& seq, int bit_depth, double noise_counts, unsigned seed = 1, int width = kW,
                       int height = kH) {
  Sequence s;
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_counts);
  const double full = (1 << bit_depth) - 1;
  for (const FringeFrame& f : seq.frames()) {
    Image<std::uint16_t> img(width, height);
    for (int y = 0; y < height; ++y)
      for (int x = 0; x < width; ++x) {
        const double a = f.axis == Axis::kU ? true_u(x, y) : true_v(x, y);
        double I = 0.9 * full * f.value(a) + (noise_counts > 0 ? noise(rng) : 0.0);
        img(x, y) = static_cast<std::uint16_t>(std::clamp(std::round(I), 0.0, full));
      }
    s.shown.push_back(f);
    s.images.push_back(std::move(img));
  }
  return s;
}

TEST(FastAtan2, ErrorBelowHalfMicroradian) {
  double worst = 0;
  for (int i = 0; i < 200000; ++i) {
    const double t = 2.0 * std::numbers::pi * i / 200000.0;
    for (double r : {1e-3, 1.0, 3000.0}) {
      const float y = static_cast<float>(r * std::sin(t)), x = static_cast<float>(r * std::cos(t));
      const double err = std::remainder(fast_atan2(y, x) - std::atan2(static_cast<double>(y), static_cast<double>(x)),
                                        2.0 * std::numbers::pi);
      worst = std::max(worst, std::abs(err));
    }
  }
  EXPECT_LT(worst, 5e-7);
}

TEST(Decode, RecoversAbsoluteScreenCoordinates) {
  const Sequence s = make_sequence(default_sequence(kScreenW, kScreenH), 16, 0.0);
  const auto c = s.captured();
  auto r = decode(c, 16, kScreenW, kScreenH);
  ASSERT_TRUE(r.ok()) << r.error().message();
  double worst = 0;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      ASSERT_EQ(r->reject(x, y), 0) << x << "," << y;
      worst = std::max({worst, std::abs(r->u(x, y) - true_u(x, y)), std::abs(r->v(x, y) - true_v(x, y))});
    }
  EXPECT_LT(worst, 2e-3);
  EXPECT_EQ(r->stats.valid, static_cast<std::size_t>(kW * kH));
  EXPECT_NEAR(r->modulation(3, 3), 0.9 * 0.45, 1e-3);
}

TEST(Decode, UncertaintyMatchesScatter) {
  // 12-bit, 0.5 % of full scale noise: the reported sigma_u agrees with the
  // actual error scatter and with sqrt(2/N) sigma / B.
  const FringeSequence seq = default_sequence(kScreenW, kScreenH);
  double sum_e2 = 0, sum_s2 = 0, n = 0;
  for (unsigned seed = 1; seed <= 4; ++seed) {
    const Sequence s = make_sequence(seq, 12, 0.005 * 4095, seed);
    const auto c = s.captured();
    auto r = decode(c, 12, kScreenW, kScreenH, DecodeOptions{.erode_px = 0});
    ASSERT_TRUE(r.ok());
    ASSERT_EQ(r->stats.order_errors, 0u);
    for (int y = 0; y < kH; ++y)
      for (int x = 0; x < kW; ++x) {
        const double e = r->u(x, y) - true_u(x, y);
        sum_e2 += e * e;
        sum_s2 += r->sigma_u(x, y) * r->sigma_u(x, y);
        n += 1;
      }
  }
  const double rms = std::sqrt(sum_e2 / n), reported = std::sqrt(sum_s2 / n);
  // Theory for the fused estimate (B = 0.9*0.45 of full scale everywhere).
  double info = 0;
  for (double T : seq.periods_u_px) {
    const double s = T / (2 * std::numbers::pi) * std::sqrt(2.0 / seq.steps) * 0.005 / (0.9 * 0.45);
    info += 1.0 / (s * s);
  }
  const double theory = 1.0 / std::sqrt(info);
  EXPECT_NEAR(rms, theory, 0.1 * theory);
  EXPECT_NEAR(reported, theory, 0.1 * theory);
}

// The demo's stripes (docs/accuracy.md "Stress maps"): a systematic error of the finest period that repeats
// every P = T / gcd(T, N) panel px (4 px for 32 px and 8 steps: the panel's
// 8-bit levels, gamma, its pixel structure) is measured on the decoded map
// and removed; the coarser periods' errors stay out of the coordinate
// unless fuse_periods asks for the old weighted mean.
TEST(Decode, ThePanelPeriodicErrorOfTheFinestPeriodIsRemoved) {
  constexpr int W = 256, H = 128;  // enough pixels for every bin of the correction
  const auto u_of = [](int x, int y) { return 300.0 + 13.7137 * x + 1.3179 * y; };  // not on a lattice of the bins
  const auto v_of = [](int x, int y) { return 200.0 + 0.9213 * x + 15.1371 * y; };
  const double amplitude = 0.05;  // px, of the finest period's coordinate
  const FringeSequence seq = default_sequence(kScreenW, kScreenH);
  const double finest = seq.periods_u_px.back();
  std::vector<FringeFrame> shown;
  std::vector<Image<std::uint16_t>> images;
  for (const FringeFrame& f : seq.frames()) {
    Image<std::uint16_t> img(W, H);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        double a = f.axis == Axis::kU ? u_of(x, y) : v_of(x, y);
        if (f.period_px == finest) a += amplitude * std::sin(2 * std::numbers::pi * a / 4.0);
        img(x, y) = static_cast<std::uint16_t>(std::round(0.9 * 65535 * f.value(a)));
      }
    shown.push_back(f);
    images.push_back(std::move(img));
  }
  std::vector<CapturedFrame> c;
  for (std::size_t i = 0; i < shown.size(); ++i) c.push_back({shown[i], &images[i]});
  const auto rms_error = [&](const DecodeOptions& o) {
    auto r = decode(c, 16, kScreenW, kScreenH, o);
    EXPECT_TRUE(r.ok());
    double e2 = 0;
    int n = 0;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        if (r->reject(x, y) == 0) {
          const double du = r->u(x, y) - u_of(x, y), dv = r->v(x, y) - v_of(x, y);
          e2 += du * du + dv * dv;
          n += 2;
        }
    EXPECT_GT(n, W * H);
    return std::sqrt(e2 / n);
  };
  const double raw = rms_error(DecodeOptions{.periodic_correction = false});
  const double corrected = rms_error(DecodeOptions{});
  const double fused = rms_error(DecodeOptions{.fuse_periods = true});
  std::printf("periodic error %.2g px RMS: %.3g px without the correction, %.3g px with it, %.3g px fused\n", amplitude / std::sqrt(2.0),
              raw, corrected, fused);
  EXPECT_NEAR(raw, amplitude / std::sqrt(2.0), 0.15 * amplitude);  // the injected error, as decoded
  EXPECT_LT(corrected, 0.2 * raw);  // 0.0047 of 0.0354 px measured: the local fit passes a little of the aliased error
  EXPECT_GT(fused, 0.5 * raw);  // the old weighted mean has no correction
}

TEST(Decode, RejectsPixelsWhoseOrdersDisagree) {
  Sequence s = make_sequence(default_sequence(kScreenW, kScreenH), 16, 0.0);
  // Corrupt the coarsest u period at pixel (10, 10): shift its phase by a
  // third of the middle period, so the middle order becomes ambiguous.
  const FringeSequence seq = default_sequence(kScreenW, kScreenH);
  const double shift = seq.periods_u_px[1] / 3.0;
  for (std::size_t i = 0; i < s.shown.size(); ++i) {
    const FringeFrame& f = s.shown[i];
    if (f.axis == Axis::kU && f.period_px == seq.periods_u_px[0])
      s.images[i](10, 10) = static_cast<std::uint16_t>(std::round(0.9 * 65535 * f.value(true_u(10, 10) + shift)));
  }
  const auto c = s.captured();
  auto r = decode(c, 16, kScreenW, kScreenH, DecodeOptions{.erode_px = 0});
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->reject(10, 10) & kRejectOrder);
  EXPECT_TRUE(std::isnan(r->u(10, 10)));
  EXPECT_EQ(r->stats.order_errors, 1u);
  EXPECT_EQ(r->reject(11, 10), 0);
}

TEST(Decode, MasksLowModulationAndClippingAndErodes) {
  Sequence s = make_sequence(default_sequence(kScreenW, kScreenH), 12, 0.0);
  for (auto& img : s.images) {
    img(5, 5) = 100;    // no fringe: modulation 0
    // Overexposed: the bright steps saturate, the fringe is still there.
    img(30, 20) = static_cast<std::uint16_t>(std::min(2 * img(30, 20), 4095));
  }
  const auto c = s.captured();
  auto r = decode(c, 12, kScreenW, kScreenH, DecodeOptions{.erode_px = 1});
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->reject(5, 5) & kRejectLowModulation);
  EXPECT_TRUE(r->reject(30, 20) & kRejectClipped);
  EXPECT_EQ(r->reject(6, 6), kRejectEroded);
  EXPECT_EQ(r->reject(7, 7), 0);
  EXPECT_EQ(r->stats.eroded, 16u);
}

Error decode_error(const Sequence& s, int screen_w = kScreenW) {
  const auto c = s.captured();
  auto r = decode(c, 12, screen_w, kScreenH);
  EXPECT_FALSE(r.ok());
  return r.ok() ? Error{} : r.error();
}

TEST(Decode, BadInputNamesTheField) {
  const FringeSequence seq = default_sequence(kScreenW, kScreenH);
  {
    FringeSequence two = seq;
    two.steps = 2;
    EXPECT_EQ(decode_error(make_sequence(two, 12, 0)).field, "frames[0].steps");
  }
  {
    Sequence s = make_sequence(seq, 12, 0);
    s.shown.erase(s.shown.begin() + 3);
    s.images.erase(s.images.begin() + 3);
    EXPECT_EQ(decode_error(s).field, "steps");
  }
  {
    Sequence s = make_sequence(seq, 12, 0);
    s.shown[4].step = 3;
    EXPECT_EQ(decode_error(s).field, "frames[4].step");
  }
  {
    Sequence s = make_sequence(seq, 12, 0);
    s.images[7] = Image<std::uint16_t>(kW + 1, kH);
    EXPECT_EQ(decode_error(s).field, "frames[7].file");
  }
  {
    // A screen wider than the coarsest period: phase is not absolute.
    EXPECT_EQ(decode_error(make_sequence(seq, 12, 0), 5000).field, "period_px");
  }
  {
    FringeSequence u_only = seq;
    u_only.periods_v_px.clear();
    EXPECT_EQ(decode_error(make_sequence(u_only, 12, 0)).field, "axis");
  }
}

// The decoder fed during a capture gives decode()'s bits, whatever the
// order in which the frames come, and holds one group of steps at a time
// when they come in the sequence's order.
void expect_same_bits(const Image<float>& a, const Image<float>& b, const char* what) {
  ASSERT_EQ(a.data.size(), b.data.size()) << what;
  EXPECT_EQ(std::memcmp(a.data.data(), b.data.data(), a.data.size() * sizeof(float)), 0) << what;
}

void expect_same_decode(const DecodeResult& a, const DecodeResult& b) {
  expect_same_bits(a.u, b.u, "u");
  expect_same_bits(a.v, b.v, "v");
  expect_same_bits(a.sigma_u, b.sigma_u, "sigma_u");
  expect_same_bits(a.sigma_v, b.sigma_v, "sigma_v");
  expect_same_bits(a.modulation, b.modulation, "modulation");
  EXPECT_EQ(a.reject.data, b.reject.data);
  EXPECT_EQ(a.stats.valid, b.stats.valid);
  EXPECT_EQ(a.stats.eroded, b.stats.eroded);
  EXPECT_EQ(a.warnings, b.warnings);
}

// 12-bit frames with noise and a dark, a clipped and an order-error pixel,
// so that every reject reason and the erosion take part.
Sequence rich_sequence() {
  Sequence s = make_sequence(default_sequence(kScreenW, kScreenH), 12, 6.0, 7);
  const FringeSequence seq = default_sequence(kScreenW, kScreenH);
  for (std::size_t i = 0; i < s.shown.size(); ++i) {
    s.images[i](5, 5) = 100;
    s.images[i](30, 20) = static_cast<std::uint16_t>(std::min(2 * s.images[i](30, 20), 4095));
    const FringeFrame& f = s.shown[i];
    if (f.axis == Axis::kV && f.period_px == seq.periods_v_px[0])
      s.images[i](40, 30) = static_cast<std::uint16_t>(std::round(0.9 * 4095 * f.value(true_v(40, 30) + seq.periods_v_px[1] / 3.0)));
  }
  return s;
}

TEST(SequenceDecoder, FramesInSequenceOrderGiveDecodesBitsHoldingOneGroup) {
  const Sequence s = rich_sequence();
  const DecodeOptions o{.erode_px = 1};
  auto batch = decode(s.captured(), 12, kScreenW, kScreenH, o);
  ASSERT_TRUE(batch.ok()) << batch.error().message();
  ASSERT_GT(batch->stats.order_errors + batch->stats.clipped + batch->stats.low_modulation + batch->stats.eroded, 3u);

  auto d = SequenceDecoder::create(s.shown, 12, kScreenW, kScreenH, o);
  ASSERT_TRUE(d.ok()) << d.error().message();
  for (std::size_t k = 0; k < s.images.size(); ++k) {
    Image<std::uint16_t> copy = s.images[k];
    ASSERT_TRUE(d->add(k, std::move(copy)).ok());
    // Each group of 8 steps is folded and let go when its last step comes.
    EXPECT_EQ(d->frames_held(), (k + 1) % 8) << k;
  }
  EXPECT_EQ(d->peak_frames_held(), 8u);
  auto streamed = d->finish();
  ASSERT_TRUE(streamed.ok()) << streamed.error().message();
  expect_same_decode(*batch, *streamed);
}

TEST(SequenceDecoder, FramesInAnyOrderGiveTheSameBits) {
  const Sequence s = rich_sequence();
  auto batch = decode(s.captured(), 12, kScreenW, kScreenH);
  ASSERT_TRUE(batch.ok());
  // v before u, finest period first, steps backwards: every group waits
  // for the one before it in the fold order.
  auto d = SequenceDecoder::create(s.shown, 12, kScreenW, kScreenH);
  ASSERT_TRUE(d.ok());
  for (std::size_t k = s.images.size(); k-- > 0;) ASSERT_TRUE(d->add(k, &s.images[k]).ok());
  EXPECT_EQ(d->peak_frames_held(), s.images.size());
  auto streamed = d->finish();
  ASSERT_TRUE(streamed.ok());
  expect_same_decode(*batch, *streamed);
  // Every fold at the end (decode()'s way) and folds as groups complete
  // (the capture's) in one decoder: half the frames deferred.
  auto mixed = SequenceDecoder::create(s.shown, 12, kScreenW, kScreenH);
  ASSERT_TRUE(mixed.ok());
  for (std::size_t k = 0; k < s.images.size(); ++k)
    ASSERT_TRUE((k % 2 ? mixed->add(k, &s.images[k]) : mixed->add_deferred(k, &s.images[k])).ok());
  auto m = mixed->finish();
  ASSERT_TRUE(m.ok());
  expect_same_decode(*batch, *m);
}

TEST(SequenceDecoder, BadFramesNameTheFieldAndMissingOnesAreRefused) {
  const Sequence s = make_sequence(default_sequence(kScreenW, kScreenH), 12, 0);
  auto d = SequenceDecoder::create(s.shown, 12, kScreenW, kScreenH);
  ASSERT_TRUE(d.ok());
  Status st = d->add(48, &s.images[0]);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "frames[48]");
  ASSERT_TRUE(d->add(0, &s.images[0]).ok());
  st = d->add(0, &s.images[0]);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "frames[0]");
  const Image<std::uint16_t> wider(kW + 1, kH);
  st = d->add(1, &wider);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "frames[1].file");
  Image<std::uint16_t> short_data(kW, kH);
  short_data.data.pop_back();
  st = d->add(1, &short_data);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "frames[1].file");
  auto r = d->finish();
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "frames[1]");
  EXPECT_NE(r.error().message().find("not received"), std::string::npos);

  FringeSequence two = default_sequence(kScreenW, kScreenH);
  two.steps = 2;
  auto bad = SequenceDecoder::create(two.frames(), 12, kScreenW, kScreenH);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().field, "frames[0].steps");
  auto depth = SequenceDecoder::create(s.shown, 17, kScreenW, kScreenH);
  ASSERT_FALSE(depth.ok());
  EXPECT_EQ(depth.error().field, "bit_depth");
}

// The kernels are built for the x86-64 baseline, SSE4.2, AVX2 and AVX-512
// with 4, 4, 8 and 16 lanes; each gives the same bits, so a result does not depend on
// the controller's CPU. A width that fills no whole vector (301 = 18 x 16
// + 13) puts pixels in the padded blocks and the unpaired last columns;
// even and odd step counts, noise, dark, clipped and ambiguous pixels, the
// fused and the finest-period coordinate take every path.
TEST(Decode, EveryInstructionSetGivesTheSameBits) {
  const std::vector<decode_kernels::Isa> isas = decode_kernels::supported();
  std::printf("instruction sets on this CPU:");
  for (decode_kernels::Isa isa : isas) std::printf(" %s", std::string(decode_kernels::name(isa)).c_str());
  std::printf("\n");
  ASSERT_EQ(isas.front(), decode_kernels::Isa::kBaseline);
  for (int steps : {8, 5}) {
    FringeSequence seq = default_sequence(kScreenW, kScreenH);
    seq.steps = steps;
    Sequence s = make_sequence(seq, 12, 20.0, 3, 301, 37);
    for (std::size_t i = 0; i < s.shown.size(); ++i) {
      for (int x = 0; x < 301; x += 37) s.images[i](x, 11) = 90;                 // dark
      s.images[i](299, 30) = static_cast<std::uint16_t>(std::min(3 * s.images[i](299, 30), 4095));  // clipped
    }
    for (bool fuse : {false, true}) {
      DecodeOptions o;
      o.fuse_periods = fuse;
      o.instruction_set = decode_kernels::Isa::kBaseline;
      auto base = decode(s.captured(), 12, kScreenW, kScreenH, o);
      ASSERT_TRUE(base.ok()) << base.error().message();
      // Past x = 65 the pixels look beyond the screen: order errors.
      ASSERT_GT(base->stats.low_modulation, 0u);
      ASSERT_GT(base->stats.clipped, 0u);
      ASSERT_GT(base->stats.order_errors, 0u);
      ASSERT_GT(base->stats.valid, 2000u);
      std::vector<const Image<std::uint16_t>*> group;
      for (int n = 0; n < steps; ++n) group.push_back(&s.images[static_cast<std::size_t>(n)]);
      const PhaseMap base_phase = decode_phase(group, 4095, decode_kernels::Isa::kBaseline);
      for (decode_kernels::Isa isa : isas) {
        SCOPED_TRACE(std::string(decode_kernels::name(isa)) + " steps " + std::to_string(steps) + (fuse ? " fused" : ""));
        o.instruction_set = isa;
        auto r = decode(s.captured(), 12, kScreenW, kScreenH, o);
        ASSERT_TRUE(r.ok()) << r.error().message();
        expect_same_decode(*base, *r);
        const PhaseMap p = decode_phase(group, 4095, isa);
        expect_same_bits(base_phase.phase, p.phase, "phase");
        expect_same_bits(base_phase.modulation, p.modulation, "phase modulation");
        expect_same_bits(base_phase.background, p.background, "background");
        expect_same_bits(base_phase.noise, p.noise, "noise");
        EXPECT_EQ(base_phase.clipped.data, p.clipped.data);
      }
    }
  }
  // One the CPU does not have (or that does not exist) is refused by name.
  DecodeOptions o;
  o.instruction_set = static_cast<decode_kernels::Isa>(9);
  const Status st = validate(o);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.error().field, "instruction_set");
}

// The fold and the passes after it cut into bands of rows, run on threads:
// the same bits as one band, for a decode after the capture and for one
// fed during it (whose estimate spans folds), whatever the band count,
// rows fewer than bands included.
void on_threads(int count, const std::function<void(int)>& task) {
  std::vector<std::thread> threads;
  for (int k = 1; k < count; ++k) threads.emplace_back(task, k);
  task(0);
  for (std::thread& t : threads) t.join();
}

TEST(Decode, BandsOnThreadsGiveTheSameBits) {
  const Sequence s = rich_sequence();
  const DecodeOptions one{.erode_px = 1};
  auto base = decode(s.captured(), 12, kScreenW, kScreenH, one);
  ASSERT_TRUE(base.ok()) << base.error().message();
  for (int tasks : {2, 3, 7, kH + 5}) {
    SCOPED_TRACE("tasks " + std::to_string(tasks));
    DecodeOptions o = one;
    o.parallel_tasks = tasks;
    o.parallel_for = on_threads;
    auto r = decode(s.captured(), 12, kScreenW, kScreenH, o);
    ASSERT_TRUE(r.ok()) << r.error().message();
    expect_same_decode(*base, *r);
    EXPECT_EQ(base->stats.low_modulation, r->stats.low_modulation);
    EXPECT_EQ(base->stats.clipped, r->stats.clipped);
    EXPECT_EQ(base->stats.order_errors, r->stats.order_errors);
    auto d = SequenceDecoder::create(s.shown, 12, kScreenW, kScreenH, o);
    ASSERT_TRUE(d.ok()) << d.error().message();
    for (std::size_t k = 0; k < s.images.size(); ++k) ASSERT_TRUE(d->add(k, &s.images[k]).ok());
    auto streamed = d->finish();
    ASSERT_TRUE(streamed.ok()) << streamed.error().message();
    expect_same_decode(*base, *streamed);
  }
  DecodeOptions bad = one;
  bad.parallel_tasks = 0;
  EXPECT_EQ(validate(bad).error().field, "parallel_tasks");
  bad.parallel_tasks = 65;
  EXPECT_EQ(validate(bad).error().field, "parallel_tasks");
  bad.parallel_tasks = 2;
  EXPECT_EQ(validate(bad).error().field, "parallel_for");
  auto refused = decode(s.captured(), 12, kScreenW, kScreenH, bad);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.error().field, "parallel_for");
}

}  // namespace
}  // namespace pmd
