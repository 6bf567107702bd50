#include "metrology/fringe/decode_kernels.hpp"
#include "metrology/fringe/decode.hpp"
#include "metrology/core/isa.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numbers>

// Each kernel is one template, built for every instruction set with the
// lane width that set's registers hold: 4 floats on the x86-64 baseline
// (SSE2), with SSE4.2 (x86-64-v2: the unsigned 16-bit minimum and the
// widening the baseline emulates) and on ARM (NEON), 8 with AVX2, 16 with
// AVX-512. The caller chooses (DecodeOptions::instruction_set: by default
// the widest the CPU has).
// GCC and Clang warn that a function passing an AVX vector by value has
// another ABI when built without AVX; every function here that takes or
// returns one is always inlined into a function of its own instruction
// set, so no vector crosses a call.
#pragma GCC diagnostic ignored "-Wpsabi"

namespace pmd::decode_kernels {

namespace {

constexpr float kTwoPi = 2.0f * std::numbers::pi_v<float>;
constexpr float kPi = std::numbers::pi_v<float>;

// Pixels per chunk: a chunk's sums and the axis's estimate for it stay in
// the first-level cache between the two halves of a fold. The frames are
// prefetched this many chunks ahead (2, 4 and 8 measured: 4 kept, the
// differences within this machine's noise).
constexpr int kChunk = 256;
constexpr int kPrefetchChunks = 4;

template <int L>
struct Vec {
  typedef float f32 __attribute__((vector_size(4 * L)));
  typedef std::int32_t i32 __attribute__((vector_size(4 * L)));
  typedef std::uint16_t u16 __attribute__((vector_size(2 * L)));
};

template <int L>
PMD_INLINE typename Vec<L>::u16 load_u16(const std::uint16_t* p) {
  typename Vec<L>::u16 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

template <int L>
PMD_INLINE typename Vec<L>::i32 widen(typename Vec<L>::u16 v) {
  return __builtin_convertvector(v, typename Vec<L>::i32);
}

// Through int32: one cvtdq2ps; a direct u16 -> f32 conversion goes lane by
// lane.
template <int L>
PMD_INLINE typename Vec<L>::f32 to_float(typename Vec<L>::i32 v) {
  return __builtin_convertvector(v, typename Vec<L>::f32);
}

template <class V>
PMD_INLINE void store(float* p, V v) {
  std::memcpy(p, &v, sizeof v);
}

// The sums of one group over its N steps for a chunk of pixels.
// Intensities are shifted by the first step's value so that the sum of
// squares stays small enough in float for the residual; the shift does
// not change C and S because the shifts d_n are equally spaced.
struct Sums {
  alignas(64) float c[kChunk], s[kChunk], a[kChunk], q[kChunk], lo[kChunk], hi[kChunk];
};

// L pixels from x of every step's row: the accumulators stay in registers
// while the N rows stream through. Without Noise, the sums that only the
// residual noise needs (a, q) are left out.
template <int L, bool Noise>
PMD_INLINE void accumulate_lanes(const std::uint16_t* const* rows, int x, const Group& g, Sums& out, int i) {
  using F = typename Vec<L>::f32;
  using I32 = typename Vec<L>::i32;
  using U16 = typename Vec<L>::u16;
  const std::size_t N = static_cast<std::size_t>(g.steps);
  // In integers until a difference is formed: the differences of counts
  // below 2^16 are exact in float, so converting the difference (one
  // conversion a pair) gives the bits that converting both counts and
  // subtracting did. The darkest and brightest step stay 16-bit.
  const U16 r0 = load_u16<L>(rows[0] + x);
  const I32 i0 = widen<L>(r0);
  F c = {}, s = {}, a = {}, q = {};
  U16 lo = r0, hi = r0;
  std::size_t n0 = 1;
  if (N % 2 == 0) {
    // Even N: steps n and n + N/2 have opposite cos and sin, so each pair
    // costs one multiply-add per sum instead of two.
    const std::size_t h = N / 2;
    for (std::size_t n = 0; n < h; ++n) {
      const U16 r1 = load_u16<L>(rows[n] + x), r2 = load_u16<L>(rows[n + h] + x);
      const I32 i1 = widen<L>(r1), i2 = widen<L>(r2);
      const F e = to_float<L>(i1 - i2);  // d1 - d2
      c += e * g.cosd[n];
      s += e * g.sind[n];
      if constexpr (Noise) {
        const F d1 = to_float<L>(i1 - i0), d2 = to_float<L>(i2 - i0);
        a += d1 + d2;
        q += d1 * d1 + d2 * d2;
      }
      lo = r1 < lo ? r1 : lo;
      hi = r1 > hi ? r1 : hi;
      lo = r2 < lo ? r2 : lo;
      hi = r2 > hi ? r2 : hi;
    }
    n0 = N;
  }
  for (std::size_t n = n0; n < N; ++n) {
    const U16 r = load_u16<L>(rows[n] + x);
    const F d = to_float<L>(widen<L>(r) - i0);
    c += d * g.cosd[n];
    s += d * g.sind[n];
    if constexpr (Noise) {
      a += d;
      q += d * d;
    }
    lo = r < lo ? r : lo;
    hi = r > hi ? r : hi;
  }
  store(out.c + i, c);
  store(out.s + i, s);
  if constexpr (Noise) {
    store(out.a + i, a);
    store(out.q + i, q);
  }
  store(out.lo + i, to_float<L>(widen<L>(lo)));
  store(out.hi + i, to_float<L>(widen<L>(hi)));
}

// The same sums for one pixel, step by step without pairing the steps:
// how the decoder has always summed the last width % 4 columns of a row
// (its 4-lane blocks did not reach them). Kept for them so that a decode
// gives the bits earlier firmware gave for the same frames: for even N the
// two orders round differently, and the residual noise, a difference of
// large sums, by up to a few per cent.
template <bool Noise>
PMD_INLINE void accumulate_unpaired(const std::uint16_t* const* rows, int x, const Group& g, Sums& out, int i) {
  const float r0 = rows[0][x];
  float c = 0, s = 0, a = 0, q = 0, lo = r0, hi = r0;
  for (int n = 1; n < g.steps; ++n) {
    const float r = rows[n][x];
    const float d = r - r0;
    c += d * g.cosd[n];
    s += d * g.sind[n];
    if constexpr (Noise) {
      a += d;
      q += d * d;
    }
    lo = std::min(lo, r);
    hi = std::max(hi, r);
  }
  out.c[i] = c;
  out.s[i] = s;
  if constexpr (Noise) {
    out.a[i] = a;
    out.q[i] = q;
  }
  out.lo[i] = lo;
  out.hi[i] = hi;
}

// The sums of `n` pixels from x0 of a row `width` wide. Lanes that fill no
// whole vector are copied to a zero-padded block and summed the same way,
// so a pixel's arithmetic does not depend on the lane width.
template <int L, bool Noise>
PMD_INLINE void accumulate(const std::uint16_t* const* rows, int x0, int n, int width, const Group& g, Sums& out) {
  const int paired = std::min(n, width - width % 4 - x0);
  // The frames stream from memory: each step's row is read once, eight or
  // more at a time, which the hardware prefetchers follow too late (the
  // loads stalled most of the kernel's time). Ask for the cache lines
  // kPrefetchChunks chunks ahead; past a row's end that is the next row,
  // read next when the rows are contiguous, and a prefetch cannot fault.
  for (int k = 0; k < g.steps; ++k) {
    const char* ahead = reinterpret_cast<const char*>(rows[k] + x0 + kPrefetchChunks * kChunk);
    for (int b = 0; b < kChunk * 2; b += 64) __builtin_prefetch(ahead + b);
  }
  int i = 0;
  for (; i + L <= paired; i += L) accumulate_lanes<L, Noise>(rows, x0 + i, g, out, i);
  if (i < paired) {
    std::uint16_t pad[64][L] = {};  // limits::kMaxSteps
    const std::uint16_t* padded[64];
    const int left = paired - i;
    for (int k = 0; k < g.steps; ++k) {
      std::memcpy(pad[k], rows[k] + x0 + i, static_cast<std::size_t>(left) * sizeof(std::uint16_t));
      padded[k] = pad[k];
    }
    Sums tail;
    accumulate_lanes<L, Noise>(padded, 0, g, tail, 0);
    for (auto [to, from] : {std::pair{out.c, tail.c}, {out.s, tail.s}, {out.a, tail.a}, {out.q, tail.q}, {out.lo, tail.lo},
                            {out.hi, tail.hi}})
      if (Noise || (to != out.a && to != out.q))
      std::memcpy(to + i, from, static_cast<std::size_t>(left) * sizeof(float));
    i = paired;
  }
  for (; i < n; ++i) accumulate_unpaired<Noise>(rows, x0 + i, g, out, i);
}

// atan on [0, 1] by an odd degree-15 polynomial (least-max-error fit,
// 4e-8 rad), then octant folding with selects so loops vectorise.
PMD_INLINE float atan2_poly(float y, float x) {
  const float ax = std::fabs(x), ay = std::fabs(y);
  const float hi = std::max(ax, ay), lo = std::min(ax, ay);
  const float t = lo / std::max(hi, 1e-30f);  // no branch: (0, 0) gives 0
  const float t2 = t * t;
  float p = -0.00405489907f;
  p = p * t2 + 0.0218641196f;
  p = p * t2 - 0.0559139423f;
  p = p * t2 + 0.0964231079f;
  p = p * t2 - 0.139086718f;
  p = p * t2 + 0.199465736f;
  p = p * t2 - 0.333298614f;
  p = p * t2 + 0.999999336f;
  float a = p * t;
  a = ay > ax ? 0.5f * kPi - a : a;
  a = x < 0.0f ? kPi - a : a;
  return y < 0.0f ? -a : a;
}

// Rounds to the nearest integer without SSE4.1's roundps, so the loops
// vectorise on the x86-64 baseline: adding and subtracting 1.5*2^23
// leaves the integer part for |x| < 2^22 (screen coordinates are far less).
PMD_INLINE float round_fast(float x) {
  constexpr float kMagic = 12582912.0f;
  return (x + kMagic) - kMagic;
}

// The phase, modulation and residual noise of one pixel from its sums.
struct PixelPhase {
  float phase, B, B2, mean_d = 0, noise = 0;
  std::uint32_t clipped;
};

// Without Noise (sums made without a and q), mean_d and noise stay 0.
template <bool Noise>
PMD_INLINE PixelPhase phase_of(const Sums& s, int i, float fN, float dof, float b_scale, float max_count) {
  PixelPhase p;
  const float c = s.c[i], sn = s.s[i];
  const float ph = atan2_poly(-sn, c);
  p.phase = ph < 0.0f ? ph + kTwoPi : ph;
  p.B2 = (c * c + sn * sn) * b_scale;
  p.B = std::sqrt(p.B2);
  if constexpr (Noise) {
    p.mean_d = s.a[i] / fN;
    const float rss = s.q[i] - fN * p.mean_d * p.mean_d - 0.5f * fN * p.B2;
    p.noise = std::sqrt(std::max(rss, 0.0f) / dof);
  }
  p.clipped = static_cast<std::uint32_t>(s.lo[i] <= 0.0f) | static_cast<std::uint32_t>(s.hi[i] >= max_count);
  return p;
}

// One group's step of the temporal unwrapping for a chunk, from its sums:
// the order nearest the previous estimate, flagged when that choice is
// ambiguous; the inverse-variance sums; after the axis's finest period
// the reject reasons, the coordinate and its uncertainty. Low modulation
// (no wafer, stage, dust) makes the other tests meaningless (a dark pixel
// sits at 0 counts): it is reported alone. Written with masks and selects
// rather than branches so the loop vectorises.
//
// A period of weight 0 (not Weighted: it picks the order only) adds
// nothing to the sums, and its residual noise is not needed: it is not
// computed (of the default six groups, four are such). What such a period
// added before is kept to the bit: exactly +0 to each sum, except when its
// modulation is 0, where 0 x (noise / 0) made the uncertainty's sum NaN;
// that NaN is made here at run time, as the CPU makes it (0 / 0), so its
// bits are those of the arithmetic it replaces.
template <bool First, bool Last, bool Weighted>
PMD_INLINE void unwrap(const Sums& s, int n, const Group& g, float* __restrict prev, float* __restrict sw,
                       float* __restrict swu, float* __restrict sw2s2, std::uint32_t* __restrict bad,
                       float* __restrict mod, std::uint8_t* __restrict rej, float* __restrict coord,
                       float* __restrict sigma) {
  static_assert(kRejectLowModulation == 1 && kRejectClipped == 2 && kRejectOrder == 4);
  static_assert(Weighted || !Last, "the finest period makes the coordinate");
  const float fN = static_cast<float>(g.steps);
  const float dof = fN > 3.0f ? fN - 3.0f : 1.0f;
  const float b_scale = 4.0f / (fN * fN);
  const float T = g.period, invT = 1.0f / T, T_over_2pi = T / kTwoPi;
  const float resid_k = g.order_residual, wscale = g.weight_scale, noise_gain = g.noise_gain;
  const float start = g.start, min_mod = g.min_modulation, max_count = g.max_count;
  const float zero_weight_nan = Weighted ? 0.0f : wscale / wscale;  // 0 / 0 at run time
  for (int i = 0; i < n; ++i) {
    const PixelPhase p = phase_of<Weighted>(s, i, fN, dof, b_scale, max_count);
    const float B = p.B;
    const float m_all = std::min(mod[i], B);
    mod[i] = m_all;
    const float frac = T_over_2pi * p.phase;
    const float orders = ((First ? start : prev[i]) - frac) * invT;
    const float m = round_fast(orders);
    // clipped is 0/1; shifts instead of selects keep the loop vectorised.
    const std::uint32_t b = (First ? 0u : bad[i]) |
                            ((p.clipped << 1) | (static_cast<std::uint32_t>(std::fabs(orders - m) > resid_k) << 2));
    const float uk = frac + m * T;
    float w_sum, wu_sum, w2s2_sum;
    if constexpr (Weighted) {
      const float w = wscale * (B * invT) * (B * invT);
      const float sk = noise_gain * p.noise / B;
      w_sum = (First ? 0.0f : sw[i]) + w;
      wu_sum = (First ? 0.0f : swu[i]) + w * uk;
      w2s2_sum = (First ? 0.0f : sw2s2[i]) + w * w * sk * sk;
    } else {
      w_sum = First ? 0.0f : sw[i];
      wu_sum = First ? 0.0f : swu[i];
      w2s2_sum = (First ? 0.0f : sw2s2[i]) + (p.B2 == 0.0f ? zero_weight_nan : 0.0f);
    }
    if constexpr (Last) {
      const std::uint32_t low = m_all < min_mod ? 1u : 0u;
      rej[i] = static_cast<std::uint8_t>(rej[i] | (low | (b & (low - 1u))));
      coord[i] = wu_sum / w_sum;
      sigma[i] = std::sqrt(w2s2_sum) / w_sum;
    } else {
      prev[i] = uk;
      if (Weighted || First) {
        sw[i] = w_sum;
        swu[i] = wu_sum;
      }
      sw2s2[i] = w2s2_sum;
      bad[i] = b;
    }
  }
}

template <bool First, bool Last, bool Weighted>
PMD_INLINE void unwrap_at(const Sums& s, int n, const Group& g, const AxisRow& r, int x) {
  // The estimate is not read by the first group nor written by the last:
  // an axis folded whole needs none.
  auto at = [x](auto* p) { return p ? p + x : p; };
  unwrap<First, Last, Weighted>(s, n, g, at(r.prev), at(r.sum_w), at(r.sum_wu), at(r.sum_w2s2), at(r.bad),
                                r.modulation + x, at(r.reject), at(r.coord), at(r.sigma));
}

template <int L, bool First, bool Last, bool Weighted>
PMD_INLINE void fold_chunks(const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width) {
  Sums sums;
  for (int x = 0; x < width; x += kChunk) {
    const int n = std::min(kChunk, width - x);
    accumulate<L, Weighted>(rows, x, n, width, g, sums);
    unwrap_at<First, Last, Weighted>(sums, n, g, r, x);
  }
}

template <int L>
PMD_INLINE void fold_impl(const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width) {
  const bool weighted = g.weight_scale != 0.0f || g.last;
  if (g.last) {
    if (g.first)
      fold_chunks<L, true, true, true>(rows, g, r, width);
    else
      fold_chunks<L, false, true, true>(rows, g, r, width);
  } else if (g.first) {
    if (weighted)
      fold_chunks<L, true, false, true>(rows, g, r, width);
    else
      fold_chunks<L, true, false, false>(rows, g, r, width);
  } else if (weighted) {
    fold_chunks<L, false, false, true>(rows, g, r, width);
  } else {
    fold_chunks<L, false, false, false>(rows, g, r, width);
  }
}

template <int L>
PMD_INLINE void phase_impl(const std::uint16_t* const* rows, const Group& g, const PhaseRow& out, int width) {
  Sums sums;
  const float fN = static_cast<float>(g.steps);
  const float dof = fN > 3.0f ? fN - 3.0f : 1.0f;
  const float b_scale = 4.0f / (fN * fN);
  for (int x = 0; x < width; x += kChunk) {
    const int n = std::min(kChunk, width - x);
    accumulate<L, true>(rows, x, n, width, g, sums);
    for (int i = 0; i < n; ++i) {
      const PixelPhase p = phase_of<true>(sums, i, fN, dof, b_scale, g.max_count);
      out.phase[x + i] = p.phase;
      out.modulation[x + i] = p.B;
      out.background[x + i] = static_cast<float>(rows[0][x + i]) + p.mean_d;
      out.noise[x + i] = p.noise;
      out.clipped[x + i] = static_cast<std::uint8_t>(p.clipped);
    }
  }
}

// Branch-free so the loop vectorises where the instruction set rounds down
// and gathers (AVX2, AVX-512); a NaN coordinate takes the table at 0 and
// keeps its NaN.
PMD_INLINE void subtract_periodic_impl(float* __restrict coord, std::size_t n, const double* __restrict lut, int bins,
                                       double inv_period) {
  const double fbins = bins;
  for (std::size_t p = 0; p < n; ++p) {
    const float v = coord[p];
    const bool finite = std::isfinite(v);
    const double f = static_cast<double>(finite ? v : 0.0f) * inv_period;
    const double place = f - std::floor(f);  // 0 .. 1 of the period
    double x = place * fbins - 0.5;
    x = x < 0 ? x + fbins : x;
    const int i0 = std::min(bins - 1, static_cast<int>(x));
    const double t = x - i0;
    const float corrected = static_cast<float>(v - ((1 - t) * lut[i0] + t * lut[i0 + 1]));
    coord[p] = finite ? corrected : v;
  }
}

void fold_baseline(const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width) {
  fold_impl<4>(rows, g, r, width);
}
void phase_baseline(const std::uint16_t* const* rows, const Group& g, const PhaseRow& out, int width) {
  phase_impl<4>(rows, g, out, width);
}

void subtract_periodic_baseline(float* coord, std::size_t n, const double* lut, int bins, double inv_period) {
  subtract_periodic_impl(coord, n, lut, bins, inv_period);
}

#if PMD_ISA_X86
PMD_TARGET_SSE42 void fold_sse42(const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width) {
  fold_impl<4>(rows, g, r, width);
}
PMD_TARGET_SSE42 void phase_sse42(const std::uint16_t* const* rows, const Group& g, const PhaseRow& out, int width) {
  phase_impl<4>(rows, g, out, width);
}
PMD_TARGET_SSE42 void subtract_periodic_sse42(float* coord, std::size_t n, const double* lut, int bins, double inv_period) {
  subtract_periodic_impl(coord, n, lut, bins, inv_period);
}
PMD_TARGET_AVX2 void fold_avx2(const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width) {
  fold_impl<8>(rows, g, r, width);
}
PMD_TARGET_AVX2 void phase_avx2(const std::uint16_t* const* rows, const Group& g, const PhaseRow& out, int width) {
  phase_impl<8>(rows, g, out, width);
}
PMD_TARGET_AVX2 void subtract_periodic_avx2(float* coord, std::size_t n, const double* lut, int bins, double inv_period) {
  subtract_periodic_impl(coord, n, lut, bins, inv_period);
}
PMD_TARGET_AVX512 void subtract_periodic_avx512(float* coord, std::size_t n, const double* lut, int bins, double inv_period) {
  subtract_periodic_impl(coord, n, lut, bins, inv_period);
}
PMD_TARGET_AVX512 void fold_avx512(const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width) {
  fold_impl<16>(rows, g, r, width);
}
PMD_TARGET_AVX512 void phase_avx512(const std::uint16_t* const* rows, const Group& g, const PhaseRow& out, int width) {
  phase_impl<16>(rows, g, out, width);
}
#endif

}  // namespace

float atan2(float y, float x) { return atan2_poly(y, x); }

namespace {

// Each instruction set's build of the three kernels, by Isa.
struct Kernels {
  void (*fold)(const std::uint16_t* const*, const Group&, const AxisRow&, int);
  void (*phase)(const std::uint16_t* const*, const Group&, const PhaseRow&, int);
  void (*subtract_periodic)(float*, std::size_t, const double*, int, double);
};

const Kernels& kernels(Isa isa) {
  static constexpr Kernels kBaseline{fold_baseline, phase_baseline, subtract_periodic_baseline};
#if PMD_ISA_X86
  static constexpr Kernels kSse42{fold_sse42, phase_sse42, subtract_periodic_sse42};
  static constexpr Kernels kAvx2{fold_avx2, phase_avx2, subtract_periodic_avx2};
  static constexpr Kernels kAvx512{fold_avx512, phase_avx512, subtract_periodic_avx512};
  switch (isa) {
    case Isa::kAvx512:
      return kAvx512;
    case Isa::kAvx2:
      return kAvx2;
    case Isa::kSse42:
      return kSse42;
    case Isa::kBaseline:
      break;
  }
#else
  (void)isa;
#endif
  return kBaseline;
}

}  // namespace

void fold(Isa isa, const std::uint16_t* const* rows, const Group& g, const AxisRow& r, int width) {
  kernels(isa).fold(rows, g, r, width);
}

void phase(Isa isa, const std::uint16_t* const* rows, const Group& g, const PhaseRow& out, int width) {
  kernels(isa).phase(rows, g, out, width);
}

void subtract_periodic(Isa isa, float* coord, std::size_t n, const double* lut, int bins, double inv_period) {
  kernels(isa).subtract_periodic(coord, n, lut, bins, inv_period);
}

}  // namespace pmd::decode_kernels
