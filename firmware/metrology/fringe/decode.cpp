#include "metrology/fringe/decode.hpp"
#include "metrology/fringe/edge_extension.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <numbers>
#include <utility>

#include "metrology/core/limits.hpp"
#include "metrology/core/mask.hpp"

// The hot loops are built twice, for AVX2 and for the x86-64 baseline, and
// the loader picks one per CPU (GCC function multi-versioning): the
// controller's CPU is not fixed, and the baseline build must run anywhere.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define PMD_HOT_LOOP __attribute__((target_clones("avx2", "default")))
#else
#define PMD_HOT_LOOP
#endif

namespace pmd {

namespace {
constexpr float kTwoPi = 2.0f * std::numbers::pi_v<float>;
constexpr float kPi = std::numbers::pi_v<float>;
}  // namespace

namespace {
inline float atan2_poly(float y, float x) {
  // atan on [0, 1] by an odd degree-15 polynomial (least-max-error fit,
  // 4e-8 rad), then octant folding with selects so loops vectorise.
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
}  // namespace

float fast_atan2(float y, float x) { return atan2_poly(y, x); }

namespace {

// Per-pixel sums of one row over all N steps, 8 pixels at a time so the
// accumulators stay in registers while the N rows stream through.
// Intensities are shifted by the first step's value so that the sum of
// squares stays small enough in float for the residual; the shift does not
// change C and S because the shifts d_n are equally spaced.
constexpr int kBlock = 4;

// GCC/Clang vector extensions: 4 lanes, lowered to SSE2 on x86-64 and NEON
// on ARM, without target-specific intrinsics. Four lanes keep all six
// accumulators in registers (eight spilled to the stack).
using u16x4 = std::uint16_t __attribute__((vector_size(8)));
using f32x4 = float __attribute__((vector_size(16)));

using i32x4 = std::int32_t __attribute__((vector_size(16)));

inline f32x4 load4(const std::uint16_t* p) {
  u16x4 v;
  std::memcpy(&v, p, sizeof v);
  // Through int32: GCC turns u16 -> i32 into an unpack and i32 -> f32 into
  // one cvtdq2ps; a direct u16 -> f32 conversion goes lane by lane.
  return __builtin_convertvector(__builtin_convertvector(v, i32x4), f32x4);
}
inline void store4(float* p, f32x4 v) { std::memcpy(p, &v, sizeof v); }

void accumulate_block(const std::uint16_t* const* rows, std::size_t N, const float* cosd, const float* sind, int x0,
                      float* __restrict C, float* __restrict S, float* __restrict A, float* __restrict Q,
                      float* __restrict LO, float* __restrict HI) {
  const f32x4 f0 = load4(rows[0] + x0);
  f32x4 c = {}, s = {}, a = {}, q = {}, lo = f0, hi = f0;
  std::size_t n0 = 1;
  if (N % 2 == 0) {
    // Even N: steps n and n + N/2 have opposite cos and sin, so each pair
    // costs one multiply-add per sum instead of two.
    const std::size_t h = N / 2;
    for (std::size_t n = 0; n < h; ++n) {
      const f32x4 f1 = load4(rows[n] + x0), f2 = load4(rows[n + h] + x0);
      const f32x4 d1 = f1 - f0, d2 = f2 - f0, e = d1 - d2;
      c += e * cosd[n];
      s += e * sind[n];
      a += d1 + d2;
      q += d1 * d1 + d2 * d2;
      lo = f1 < lo ? f1 : lo;
      hi = f1 > hi ? f1 : hi;
      lo = f2 < lo ? f2 : lo;
      hi = f2 > hi ? f2 : hi;
    }
    n0 = N;
  }
  for (std::size_t n = n0; n < N; ++n) {
    const f32x4 f = load4(rows[n] + x0);
    const f32x4 d = f - f0;
    c += d * cosd[n];
    s += d * sind[n];
    a += d;
    q += d * d;
    lo = f < lo ? f : lo;
    hi = f > hi ? f : hi;
  }
  store4(C + x0, c);
  store4(S + x0, s);
  store4(A + x0, a);
  store4(Q + x0, q);
  store4(LO + x0, lo);
  store4(HI + x0, hi);
}

// The same for one pixel (row tails).
void accumulate_one(const std::uint16_t* const* rows, std::size_t N, const float* cosd, const float* sind, int x,
                    float* C, float* S, float* A, float* Q, float* LO, float* HI) {
  const float r0 = rows[0][x];
  float c = 0, s = 0, a = 0, q = 0, lo = r0, hi = r0;
  for (std::size_t n = 1; n < N; ++n) {
    const float r = rows[n][x];
    const float d = r - r0;
    c += d * cosd[n];
    s += d * sind[n];
    a += d;
    q += d * d;
    lo = std::min(lo, r);
    hi = std::max(hi, r);
  }
  C[x] = c;
  S[x] = s;
  A[x] = a;
  Q[x] = q;
  LO[x] = lo;
  HI[x] = hi;
}

PMD_HOT_LOOP void accumulate_row(const std::uint16_t* const* rows, std::size_t N, const float* cosd, const float* sind, int W,
                    float* C, float* S, float* A, float* Q, float* LO, float* HI) {
  int x0 = 0;
  for (; x0 + kBlock <= W; x0 += kBlock) accumulate_block(rows, N, cosd, sind, x0, C, S, A, Q, LO, HI);
  for (; x0 < W; ++x0) accumulate_one(rows, N, cosd, sind, x0, C, S, A, Q, LO, HI);
}

// Phase, modulation, background and residual noise of a row from its sums.
PMD_HOT_LOOP void finish(const float* __restrict c, const float* __restrict s, const float* __restrict a,
            const float* __restrict q, const float* __restrict lo, const float* __restrict hi,
            const std::uint16_t* __restrict r0, float fN, float max_count, int W, float* __restrict ph,
            float* __restrict md, float* __restrict bg, float* __restrict ns, std::uint32_t* __restrict cl) {
  const float dof = fN > 3.0f ? fN - 3.0f : 1.0f;
  const float b_scale = 4.0f / (fN * fN);
  for (int x = 0; x < W; ++x) {
    const float p = atan2_poly(-s[x], c[x]);
    ph[x] = p < 0.0f ? p + kTwoPi : p;
    const float B2 = (c[x] * c[x] + s[x] * s[x]) * b_scale;
    md[x] = std::sqrt(B2);
    const float mean_d = a[x] / fN;
    bg[x] = static_cast<float>(r0[x]) + mean_d;
    const float rss = q[x] - fN * mean_d * mean_d - 0.5f * fN * B2;
    ns[x] = std::sqrt(std::max(rss, 0.0f) / dof);
    cl[x] = (lo[x] <= 0.0f) | (hi[x] >= max_count);
  }
}

// Per-row working set of one (axis, period) group: the accumulators and the
// decoded row. Processing row by row keeps every period of a row in cache,
// so a 48-frame sequence is read once and nothing full-size is written
// besides the outputs.
struct RowDecoder {
  std::size_t N = 0;
  std::vector<float> cosd, sind;
  std::vector<float> C, S, A, Q;
  std::vector<float> lo, hi;  // darkest and brightest step
  std::vector<const std::uint16_t*> rows;
  // Outputs for the current row.
  std::vector<float> phase, modulation, background, noise;
  std::vector<std::uint32_t> clipped;  // 1 if any step hit 0 or the maximum

  RowDecoder(std::size_t steps, int width) : N(steps), cosd(steps), sind(steps) {
    for (std::size_t n = 0; n < N; ++n) {
      const double d = 2.0 * std::numbers::pi * static_cast<double>(n) / static_cast<double>(N);
      cosd[n] = static_cast<float>(std::cos(d));
      sind[n] = static_cast<float>(std::sin(d));
    }
    const auto w = static_cast<std::size_t>(width);
    for (auto* v : {&C, &S, &A, &Q, &phase, &modulation, &background, &noise}) v->resize(w);
    lo.resize(w);
    hi.resize(w);
    clipped.resize(w);
  }

  void run(const ImageView<std::uint16_t>* steps, int y, std::uint16_t max_count) {
    const int W = steps[0].width;
    rows.resize(N);
    for (std::size_t n = 0; n < N; ++n) rows[n] = steps[n].row(y);
    accumulate_row(rows.data(), N, cosd.data(), sind.data(), W, C.data(), S.data(), A.data(), Q.data(), lo.data(),
                   hi.data());
    const std::uint16_t* r0 = rows[0];
    float* c_ = C.data();
    float* s_ = S.data();
    float* a_ = A.data();
    float* q_ = Q.data();
    const float* lo_ = lo.data();
    const float* hi_ = hi.data();
    finish(c_, s_, a_, q_, lo_, hi_, r0, static_cast<float>(N), static_cast<float>(max_count), W, phase.data(), modulation.data(),
           background.data(), noise.data(), clipped.data());
  }
};

}  // namespace

PhaseMap decode_phase(std::span<const Image<std::uint16_t>* const> steps, int max_count) {
  const int W = steps.front()->width, H = steps.front()->height;
  PhaseMap out{Image<float>(W, H), Image<float>(W, H), Image<float>(W, H), Image<float>(W, H),
               Image<std::uint8_t>(W, H)};
  RowDecoder row(steps.size(), W);
  std::vector<ImageView<std::uint16_t>> views;
  for (const Image<std::uint16_t>* s : steps) views.push_back(view(*s));
  for (int y = 0; y < H; ++y) {
    row.run(views.data(), y, static_cast<std::uint16_t>(max_count));
    const std::size_t off = static_cast<std::size_t>(y) * static_cast<std::size_t>(W);
    std::copy(row.phase.begin(), row.phase.end(), out.phase.data.begin() + static_cast<std::ptrdiff_t>(off));
    std::copy(row.modulation.begin(), row.modulation.end(), out.modulation.data.begin() + static_cast<std::ptrdiff_t>(off));
    std::copy(row.background.begin(), row.background.end(), out.background.data.begin() + static_cast<std::ptrdiff_t>(off));
    std::copy(row.noise.begin(), row.noise.end(), out.noise.data.begin() + static_cast<std::ptrdiff_t>(off));
    std::copy(row.clipped.begin(), row.clipped.end(), out.clipped.data.begin() + static_cast<std::ptrdiff_t>(off));
  }
  return out;
}

namespace {

// Rounds to the nearest integer without SSE4.1's roundps, so the loops
// below vectorise on the x86-64 baseline: adding and subtracting 1.5*2^23
// leaves the integer part for |x| < 2^22 (screen coordinates are far less).
inline float round_fast(float x) {
  constexpr float kMagic = 12582912.0f;
  return (x + kMagic) - kMagic;
}

// One period's step of the unwrapping for a row (see
// SequenceDecoder::State::fold_ready). A free function with restrict
// pointers: inlined into its caller GCC 12 does not vectorise it.
__attribute__((noinline)) PMD_HOT_LOOP void unwrap_period(const float* __restrict ph, const float* __restrict md,
                                             const float* __restrict ns, const std::uint32_t* __restrict cl, float T,
                                             float noise_gain, float resid_k, float wscale, int W, float* __restrict mod_row,
                                             float* __restrict prev, float* __restrict sw, float* __restrict swu,
                                             float* __restrict sw2s2, std::uint32_t* __restrict bad) {
  const float invT = 1.0f / T, T_over_2pi = T / kTwoPi;
  for (int x = 0; x < W; ++x) {
    const float B = md[x];
    mod_row[x] = std::min(mod_row[x], B);
    const float frac = T_over_2pi * ph[x];
    const float orders = (prev[x] - frac) * invT;
    const float m = round_fast(orders);
    // clipped is 0/1; shifts instead of selects keep the loop vectorised.
    bad[x] |= (cl[x] << 1) | (static_cast<std::uint32_t>(std::fabs(orders - m) > resid_k) << 2);
    const float uk = frac + m * T;
    prev[x] = uk;
    const float w = wscale * (B * invT) * (B * invT);
    const float sk = noise_gain * ns[x] / B;
    sw[x] += w;
    swu[x] += w * uk;
    sw2s2[x] += w * w * sk * sk;
  }
}

// The end of one axis's unwrapping for a row, once all its periods are
// folded (unwrap_period): the reject reasons, the fused coordinate and its
// uncertainty. Low modulation (no wafer, stage, dust) makes the other
// tests meaningless (a dark pixel sits at 0 counts): it is reported alone.
// Written with masks rather than a select so the loop vectorises.
PMD_HOT_LOOP void finish_axis_row(const float* __restrict mod_row, const float* __restrict sw,
                                  const float* __restrict swu, const float* __restrict sw2s2,
                                  const std::uint32_t* __restrict bad, float min_mod, int W,
                                  std::uint8_t* __restrict rej_row, float* __restrict coord, float* __restrict sigma) {
  static_assert(kRejectLowModulation == 1 && kRejectClipped == 2 && kRejectOrder == 4);
  for (int x = 0; x < W; ++x) {
    const std::uint32_t low = mod_row[x] < min_mod ? 1u : 0u;
    const std::uint32_t b = low | (bad[x] & (low - 1u));
    rej_row[x] = static_cast<std::uint8_t>(rej_row[x] | b);
    coord[x] = swu[x] / sw[x];
    sigma[x] = std::sqrt(sw2s2[x]) / sw[x];
  }
}

// Erodes the valid set (reject == 0) by r pixels (square element); the
// pixels it removes are marked kRejectEroded. The image border does not
// erode: a pixel there saw the wafer as well as any other.
void erode_valid(Image<std::uint8_t>& reject, int r, DecodeStats& stats) {
  if (r <= 0) return;
  Image<std::uint8_t> valid(reject.width, reject.height);
  for (std::size_t p = 0; p < valid.size(); ++p) valid.data[p] = reject.data[p] == 0 ? 1 : 0;
  const Image<std::uint8_t> kept = erode(valid, r, Border::kValid);
  for (std::size_t p = 0; p < valid.size(); ++p)
    if (valid.data[p] && !kept.data[p]) {
      reject.data[p] = kRejectEroded;
      ++stats.eroded;
    }
}

// The finest period's systematic error is periodic on the panel: with an
// integer period T and N steps, the codes a panel pixel shows are those of
// the pixel P = T / gcd(T, N) away, one step later, so every error the
// panel adds (its 8-bit levels, gamma, its pixel structure, the blur over
// its pixels) repeats every P panel px. The decoded coordinate is smooth
// on the scale of a few camera pixels, so the residual of a local
// quadratic (Savitzky-Golay, 15 px along the image axis the coordinate
// changes fastest on), binned by the coordinate modulo P, measures that
// error; it is subtracted (linear between bins). The table is a property
// of the panel, not of the pixel, so it is measured on every k-th line
// (about 2^18 samples, thousands per bin) and applied to every pixel: the
// whole costs about one pass over the map. Returns the peak-to-valley of
// the table, or -1 when not applied.
double correct_periodic_error(Image<float>& c, double T, int N) {
  constexpr int kHalf = 7, kBins = 64;
  constexpr std::size_t kMinPerBin = 200, kSamples = std::size_t{1} << 18;
  if (!(T > 0) || T != std::round(T) || N < 1) return -1;
  const long long Ti = std::llround(T);
  long long a = Ti, b = N;
  while (b != 0) {
    const long long t = a % b;
    a = b;
    b = t;
  }
  const double P = static_cast<double>(Ti / a);
  if (P < 1 || P > 256) return -1;
  const int W = c.width, H = c.height;
  if (W < 2 * kHalf + 1 && H < 2 * kHalf + 1) return -1;
  // The image axis along which the coordinate changes fastest, from every
  // 16th row and column pair.
  double gx = 0, gy = 0;
  for (int y = 0; y + 1 < H; y += 16)
    for (int x = 0; x + 1 < W; ++x) {
      const float v = c(x, y), vx = c(x + 1, y), vy = c(x, y + 1);
      if (std::isfinite(v) && std::isfinite(vx)) gx += std::fabs(vx - v);
      if (std::isfinite(v) && std::isfinite(vy)) gy += std::fabs(vy - v);
    }
  const bool along_x = gx >= gy;
  double wk[2 * kHalf + 1];
  {
    const double m = kHalf;
    const double den = (2 * m - 1) * (2 * m + 1) * (2 * m + 3);
    for (int k = -kHalf; k <= kHalf; ++k) wk[k + kHalf] = (3 * (3 * m * m + 3 * m - 1) - 15.0 * k * k) / den;
  }
  const double inv_P = 1.0 / P;
  // The coordinate's place in its period, 0 .. 1.
  auto phase_of = [&](double v) {
    const double f = v * inv_P;
    return f - std::floor(f);
  };
  std::vector<double> sum(kBins, 0.0);
  std::vector<std::size_t> cnt(kBins, 0);
  const int lines = along_x ? H : W, len = along_x ? W : H;
  const int stride = std::max<int>(1, static_cast<int>(static_cast<std::size_t>(lines) * static_cast<std::size_t>(len) / kSamples));
  std::vector<float> line(static_cast<std::size_t>(len));
  for (int l = 0; l < lines; l += stride) {
    for (int i = 0; i < len; ++i) line[static_cast<std::size_t>(i)] = along_x ? c(i, l) : c(l, i);
    // Finite samples in a row so far: a window is whole when its last
    // 2 kHalf + 1 samples are finite.
    int run = 0;
    for (int i = 0; i < len; ++i) {
      run = std::isfinite(line[static_cast<std::size_t>(i)]) ? run + 1 : 0;
      if (run < 2 * kHalf + 1) continue;
      const int centre = i - kHalf;
      double fit = 0;
      for (int k = -kHalf; k <= kHalf; ++k) fit += wk[k + kHalf] * line[static_cast<std::size_t>(centre + k)];
      const double v = line[static_cast<std::size_t>(centre)];
      const int bi = std::min(kBins - 1, static_cast<int>(phase_of(v) * kBins));
      sum[static_cast<std::size_t>(bi)] += v - fit;
      ++cnt[static_cast<std::size_t>(bi)];
    }
  }
  std::vector<double> lut(kBins + 1);
  double mean = 0;
  for (int k = 0; k < kBins; ++k) {
    if (cnt[static_cast<std::size_t>(k)] < kMinPerBin) return -1;
    lut[static_cast<std::size_t>(k)] = sum[static_cast<std::size_t>(k)] / static_cast<double>(cnt[static_cast<std::size_t>(k)]);
    mean += lut[static_cast<std::size_t>(k)] / kBins;
  }
  double lo = INFINITY, hi = -INFINITY;
  for (int k = 0; k < kBins; ++k) {
    double& e = lut[static_cast<std::size_t>(k)];
    e -= mean;
    lo = std::min(lo, e);
    hi = std::max(hi, e);
  }
  lut[kBins] = lut[0];  // the period wraps
  // Bin k's value belongs to its centre, (k + 0.5) / kBins of the period.
  for (float& v : c.data) {
    if (!std::isfinite(v)) continue;
    double x = phase_of(v) * kBins - 0.5;
    if (x < 0) x += kBins;
    const int i0 = std::min(kBins - 1, static_cast<int>(x));
    const double t = x - i0;
    v = static_cast<float>(v - ((1 - t) * lut[static_cast<std::size_t>(i0)] + t * lut[static_cast<std::size_t>(i0 + 1)]));
  }
  return hi - lo;
}

}  // namespace

Status validate(const DecodeOptions& o) {
  if (!(o.min_modulation_fs >= 0 && o.min_modulation_fs <= 1))
    return invalid("min_modulation_fs", "must be inside 0..1 (a fraction of full scale)");
  if (!(o.max_order_residual > 0 && o.max_order_residual <= 0.5))
    return invalid("max_order_residual", "must be inside (0, 0.5] (a fraction of the finer period)");
  if (o.erode_px < 0 || o.erode_px > limits::kMaxErodePx)
    return invalid("erode_px", std::to_string(o.erode_px) + " is outside 0.." + std::to_string(limits::kMaxErodePx) +
                                   " px (the rim blur is a few px)");
  if (o.extend_px < 0 || o.extend_px > limits::kMaxErodePx)
    return invalid("extend_px", std::to_string(o.extend_px) + " is outside 0.." + std::to_string(limits::kMaxErodePx) + " px");
  return Status::Ok();
}

namespace {

// The frames of a decode all have the camera's size, and each image holds
// exactly width x height samples (the loops below index rows by width).
Status check_frame_sizes(std::span<const CapturedFrame> frames) {
  if (frames.size() > limits::kMaxFrames)
    return invalid("frames", std::to_string(frames.size()) + " frames is above the limit of " +
                                 std::to_string(limits::kMaxFrames));
  const Image<std::uint16_t>* first = frames[0].image;
  if (!first || first->size() == 0) return invalid("frames[0]", "empty image");
  if (const std::string why = limits::image_size_problem(first->width, first->height); !why.empty())
    return invalid("frames[0].file", why);
  const int W = first->width, H = first->height;
  const std::size_t samples = static_cast<std::size_t>(W) * static_cast<std::size_t>(H);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const Image<std::uint16_t>* img = frames[i].image;
    const std::string field = "frames[" + std::to_string(i) + "].file";
    if (!img || img->width != W || img->height != H)
      return invalid(field, "image size differs from frames[0] (" + std::to_string(W) + "x" + std::to_string(H) + ")");
    if (img->data.size() != samples)
      return invalid(field, "holds " + std::to_string(img->data.size()) + " samples, not width x height = " +
                                std::to_string(samples));
  }
  return Status::Ok();
}

}  // namespace

// ---------------------------------------------------------------------------
// SequenceDecoder

struct SequenceDecoder::State {
  struct Group {
    Axis axis;
    double period;
    int steps;
    std::vector<ImageView<std::uint16_t>> frames;    // index = step; empty until added
    std::vector<std::shared_ptr<const void>> owners;  // index = step; null when the caller keeps the frame
    int added = 0;
  };
  std::vector<Group> groups;  // the fold order: u coarsest..finest, then v coarsest..finest
  std::vector<std::pair<std::size_t, std::size_t>> slot;  // plan index -> (group, step)
  std::vector<std::uint8_t> added;                        // plan index -> added
  std::size_t next = 0;                                   // the next group to fold
  int bit_depth = 0, screen_w = 0, screen_h = 0;
  DecodeOptions options;
  std::vector<std::string> warnings;
  int W = 0, H = 0;  // set by the first frame
  std::size_t held = 0, peak_held = 0;
  bool finished = false;
  // The running estimate of an axis: per row while the groups being folded
  // start and end it (a decode after the capture: rows stay in cache),
  // full size while it spans folds. `bad` has the lane width of float, so
  // the loops vectorise.
  struct AxisState {
    std::vector<float> prev, sum_w, sum_wu, sum_w2s2;
    std::vector<std::uint32_t> bad;
    bool full = false;
  };
  AxisState axis[2];
  std::size_t first_group[2] = {0, 0}, last_group[2] = {0, 0};  // per axis, in `groups`
  DecodeResult res;  // modulation and reject from the first frame; u, v and sigmas as each axis ends

  // The groups of `plan` in fold order, every frame checked.
  static Expected<State> plan_groups(std::span<const FringeFrame> plan, int screen_width_px, int screen_height_px);
  void fold_ready();
};

SequenceDecoder::SequenceDecoder(std::unique_ptr<State> s) : s_(std::move(s)) {}
SequenceDecoder::SequenceDecoder(SequenceDecoder&&) noexcept = default;
SequenceDecoder& SequenceDecoder::operator=(SequenceDecoder&&) noexcept = default;
SequenceDecoder::~SequenceDecoder() = default;

Expected<SequenceDecoder::State> SequenceDecoder::State::plan_groups(std::span<const FringeFrame> plan, int screen_width_px,
                                                                    int screen_height_px) {
  if (plan.empty()) return invalid("frames", "no frames given");
  if (plan.size() > limits::kMaxFrames)
    return invalid("frames", std::to_string(plan.size()) + " frames is above the limit of " + std::to_string(limits::kMaxFrames));
  std::map<std::pair<char, double>, Group> groups;
  std::map<std::pair<char, double>, std::vector<std::uint8_t>> planned;  // per group, per step: in the plan
  std::vector<std::pair<std::pair<char, double>, std::size_t>> where(plan.size());
  for (std::size_t i = 0; i < plan.size(); ++i) {
    const FringeFrame& f = plan[i];
    const std::string field = "frames[" + std::to_string(i) + "]";
    if (f.axis != Axis::kU && f.axis != Axis::kV) return invalid(field + ".axis", "must be \"u\" or \"v\"");
    if (!(f.period_px >= limits::kMinPeriodPx && f.period_px <= limits::kMaxPeriodPx))
      return invalid(field + ".period_px", period_problem(f.period_px));
    if (f.steps < 3) return invalid(field + ".steps", "phase shifting needs at least 3 steps, got " + std::to_string(f.steps));
    // Each group allocates one slot per step: bound it before that.
    if (f.steps > limits::kMaxSteps)
      return invalid(field + ".steps",
                     std::to_string(f.steps) + " steps is above the limit of " + std::to_string(limits::kMaxSteps));
    if (f.step < 0 || f.step >= f.steps) return invalid(field + ".step", "must be in 0.." + std::to_string(f.steps - 1));
    const std::pair<char, double> key{to_char(f.axis), f.period_px};
    Group& g = groups[key];
    if (g.frames.empty()) {
      g.axis = f.axis;
      g.period = f.period_px;
      g.steps = f.steps;
      g.frames.assign(static_cast<std::size_t>(f.steps), {});
      g.owners.resize(static_cast<std::size_t>(f.steps));
    }
    if (f.steps != g.steps) return invalid(field + ".steps", "differs from other frames of the same period");
    std::vector<std::uint8_t>& steps = planned[key];
    steps.resize(static_cast<std::size_t>(g.steps), 0);
    if (steps[static_cast<std::size_t>(f.step)]) return invalid(field + ".step", "step " + std::to_string(f.step) + " appears twice");
    steps[static_cast<std::size_t>(f.step)] = 1;
    where[i] = {key, static_cast<std::size_t>(f.step)};
  }

  // Per axis, the groups from coarsest to finest.
  std::vector<std::pair<char, double>> order[2];
  FringeSequence seq;
  for (auto& [key, g] : groups) {
    const std::vector<std::uint8_t>& steps = planned[key];
    for (std::size_t n = 0; n < steps.size(); ++n)
      if (!steps[n])
        return invalid("steps", std::string("axis ") + key.first + " period " + std::to_string(g.period) + ": step " +
                                    std::to_string(n) + " is missing");
    order[g.axis == Axis::kU ? 0 : 1].push_back(key);
    (g.axis == Axis::kU ? seq.periods_u_px : seq.periods_v_px).push_back(g.period);
  }
  SequenceDecoder::State st;
  std::map<std::pair<char, double>, std::size_t> index;
  for (int a = 0; a < 2; ++a) {
    const char name = a == 0 ? 'u' : 'v';
    if (order[a].empty()) return invalid("axis", std::string("no frames for axis ") + name);
    std::sort(order[a].begin(), order[a].end(), [](const auto& l, const auto& r) { return l.second > r.second; });
    const double extent = a == 0 ? screen_width_px : screen_height_px;
    const double coarsest = order[a].front().second;
    if (coarsest < extent)
      return invalid("period_px", std::string("coarsest ") + name + " period " + std::to_string(coarsest) +
                                      " px is shorter than the screen (" + std::to_string(static_cast<int>(extent)) +
                                      " px), so its phase is not absolute");
    st.first_group[a] = st.groups.size();
    for (const auto& key : order[a]) {
      index[key] = st.groups.size();
      st.groups.push_back(std::move(groups[key]));
    }
    st.last_group[a] = st.groups.size() - 1;
  }
  st.slot.resize(plan.size());
  for (std::size_t i = 0; i < plan.size(); ++i) st.slot[i] = {index[where[i].first], where[i].second};
  st.added.assign(plan.size(), 0);
  st.warnings = period_rule_warnings(seq);
  return st;
}

Expected<SequenceDecoder> SequenceDecoder::create(std::span<const FringeFrame> plan, int bit_depth, int screen_width_px,
                                                  int screen_height_px, const DecodeOptions& options) {
  return catch_bad_alloc("frames", [&]() -> Expected<SequenceDecoder> {
    if (bit_depth < 1 || bit_depth > 16) return invalid("bit_depth", "must be 1..16");
    PMD_TRY(validate(options));
    PMD_TRY_ASSIGN(State st, State::plan_groups(plan, screen_width_px, screen_height_px));
    st.bit_depth = bit_depth;
    st.screen_w = screen_width_px;
    st.screen_h = screen_height_px;
    st.options = options;
    return SequenceDecoder(std::make_unique<State>(std::move(st)));
  });
}

namespace {

ImageView<std::uint16_t> view_or_empty(const Image<std::uint16_t>* image) {
  return image && image->size() != 0 ? view(*image) : ImageView<std::uint16_t>{};
}

}  // namespace

Status SequenceDecoder::add(std::size_t k, Image<std::uint16_t>&& image) {
  return catch_bad_alloc("frames", [&] {
    const std::size_t samples = image.data.size();
    auto owned = std::make_shared<const Image<std::uint16_t>>(std::move(image));
    return add_checked(k, view_or_empty(owned.get()), samples, owned, true);
  });
}

Status SequenceDecoder::add(std::size_t k, const Image<std::uint16_t>* image) {
  return catch_bad_alloc("frames", [&] { return add_checked(k, view_or_empty(image), image ? image->data.size() : 0, nullptr, true); });
}

Status SequenceDecoder::add(std::size_t k, ImageView<std::uint16_t> frame, std::shared_ptr<const void> owner) {
  return catch_bad_alloc("frames", [&] { return add_checked(k, frame, std::nullopt, std::move(owner), true); });
}

Status SequenceDecoder::add_deferred(std::size_t k, const Image<std::uint16_t>* image) {
  return catch_bad_alloc("frames", [&] { return add_checked(k, view_or_empty(image), image ? image->data.size() : 0, nullptr, false); });
}

Status SequenceDecoder::add_checked(std::size_t k, ImageView<std::uint16_t> image, std::optional<std::size_t> samples_held,
                                    std::shared_ptr<const void> owner, bool fold) {
  State& st = *s_;
  const std::string field = "frames[" + std::to_string(k) + "]";
  if (st.finished) return invalid(field, "the decode is finished");
  if (k >= st.added.size()) return invalid(field, "the plan has " + std::to_string(st.added.size()) + " frames");
  if (st.added[k]) return invalid(field, "added twice");
  if (image.empty()) return invalid(field, "empty image");
  if (image.stride < static_cast<std::size_t>(image.width))
    return invalid(field, "row stride " + std::to_string(image.stride) + " is less than the width " + std::to_string(image.width));
  if (st.W == 0) {
    if (const std::string why = limits::image_size_problem(image.width, image.height); !why.empty())
      return invalid(field + ".file", why);
    st.W = image.width;
    st.H = image.height;
    st.res.modulation = Image<float>(st.W, st.H, std::numeric_limits<float>::infinity());
    st.res.reject = Image<std::uint8_t>(st.W, st.H, 0);
  }
  if (image.width != st.W || image.height != st.H)
    return invalid(field + ".file", "image size differs from the first frame's (" + std::to_string(st.W) + "x" +
                                        std::to_string(st.H) + ")");
  const std::size_t samples = static_cast<std::size_t>(st.W) * static_cast<std::size_t>(st.H);
  if (samples_held && *samples_held != samples)
    return invalid(field + ".file", "holds " + std::to_string(*samples_held) + " samples, not width x height = " +
                                        std::to_string(samples));
  const auto [g, n] = st.slot[k];
  State::Group& group = st.groups[g];
  group.frames[n] = image;
  group.owners[n] = std::move(owner);
  st.added[k] = 1;
  ++group.added;
  st.peak_held = std::max(st.peak_held, ++st.held);
  if (fold) st.fold_ready();
  return Status::Ok();
}

// Folds every group whose turn it is and whose steps are all in, row by
// row: for each row, each group's phase (RowDecoder), its step of the
// temporal unwrapping (unwrap_period) and, after an axis's finest period,
// that axis's coordinate (finish_axis_row). The coarsest period is
// absolute; its representative nearest the screen centre is taken, so the
// wrap falls off the panel. Each finer period takes the order nearest the
// previous estimate and flags the pixel when that choice is ambiguous. The
// coordinate is the finest period's estimate (DecodeOptions::fuse_periods
// fuses all of them with inverse-variance weights, sigma_k proportional to
// T_k / B_k). Each pixel sees the same operations in the
// same order whatever the rows and groups of a fold, so a decode during
// the capture and one after it give the same bits.
void SequenceDecoder::State::fold_ready() {
  std::size_t end = next;
  while (end < groups.size() && groups[end].added == groups[end].steps) ++end;
  if (end == next) return;
  const auto w = static_cast<std::size_t>(W);
  const std::size_t n = w * static_cast<std::size_t>(H);
  auto in_run = [&](std::size_t g) { return g >= next && g < end; };
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int a = 0; a < 2; ++a) {
    AxisState& st = axis[a];
    if (in_run(first_group[a])) {
      st.full = !in_run(last_group[a]);
      const std::size_t size = st.full ? n : w;
      for (auto* v : {&st.prev, &st.sum_w, &st.sum_wu, &st.sum_w2s2}) v->resize(size);
      st.bad.resize(size);
    }
    if (in_run(last_group[a])) {
      (a == 0 ? res.u : res.v) = Image<float>(W, H, nan);
      (a == 0 ? res.sigma_u : res.sigma_v) = Image<float>(W, H, nan);
    }
  }
  const auto max_count = static_cast<std::uint16_t>((1 << bit_depth) - 1);
  const float min_mod = static_cast<float>(options.min_modulation_fs) * static_cast<float>(max_count);
  std::vector<RowDecoder> rows;
  for (std::size_t g = next; g < end; ++g) rows.emplace_back(groups[g].frames.size(), W);
  for (int y = 0; y < H; ++y) {
    const std::size_t off = static_cast<std::size_t>(y) * w;
    float* mod_row = res.modulation.data.data() + off;
    for (std::size_t g = next; g < end; ++g) {
      const Group& grp = groups[g];
      const int a = grp.axis == Axis::kU ? 0 : 1;
      AxisState& st = axis[a];
      const std::size_t so = st.full ? off : 0;
      float* prev = st.prev.data() + so;
      float* sw = st.sum_w.data() + so;
      float* swu = st.sum_wu.data() + so;
      float* sw2s2 = st.sum_w2s2.data() + so;
      std::uint32_t* bad = st.bad.data() + so;
      const bool first = g == first_group[a];
      if (first) {
        const float extent = static_cast<float>(a == 0 ? screen_w : screen_h);
        std::fill(prev, prev + w, 0.5f * extent);
        std::fill(sw, sw + w, 0.0f);
        std::fill(swu, swu + w, 0.0f);
        std::fill(sw2s2, sw2s2 + w, 0.0f);
        std::fill(bad, bad + w, 0u);
      }
      RowDecoder& row = rows[g - next];
      row.run(grp.frames.data(), y, max_count);
      const float T = static_cast<float>(grp.period);
      const float noise_gain = T / kTwoPi * std::sqrt(2.0f / static_cast<float>(row.N));
      // The coarsest period is never ambiguous.
      const float resid_k = first ? std::numeric_limits<float>::infinity() : static_cast<float>(options.max_order_residual);
      // Only the finest period makes the coordinate unless fuse_periods:
      // the coarser ones pick its order. Their (B/T)^2 weight (1.4 % for
      // 271 px against 32 px) suits white noise, but their systematic error
      // (the panel's 8-bit levels: 0.07 px RMS at 271 px) is T/32 times the
      // finest's in px, and through that weight it was the largest
      // structured error of the fused coordinate (docs/decisions.md).
      const float wscale = (options.fuse_periods || g == last_group[a]) ? 1.0f : 0.0f;
      unwrap_period(row.phase.data(), row.modulation.data(), row.noise.data(), row.clipped.data(), T, noise_gain, resid_k, wscale, W,
                    mod_row, prev, sw, swu, sw2s2, bad);
      if (g == last_group[a])
        finish_axis_row(mod_row, sw, swu, sw2s2, bad, min_mod, W, res.reject.data.data() + off,
                        (a == 0 ? res.u : res.v).data.data() + off, (a == 0 ? res.sigma_u : res.sigma_v).data.data() + off);
    }
  }
  for (std::size_t g = next; g < end; ++g) {
    held -= static_cast<std::size_t>(groups[g].steps);
    groups[g].frames.assign(groups[g].frames.size(), {});
    groups[g].owners.assign(groups[g].owners.size(), nullptr);  // owned frames and camera buffers go here
  }
  for (int a = 0; a < 2; ++a)
    if (in_run(last_group[a])) axis[a] = AxisState{};
  next = end;
}

Expected<DecodeResult> SequenceDecoder::finish() {
  return catch_bad_alloc("frames", [&]() -> Expected<DecodeResult> {
    State& st = *s_;
    if (st.finished) return invalid("frames", "the decode is finished");
    for (std::size_t k = 0; k < st.added.size(); ++k)
      if (!st.added[k]) return invalid("frames[" + std::to_string(k) + "]", "not received");
    st.fold_ready();  // what add_deferred() left
    st.finished = true;
    DecodeResult res = std::move(st.res);
    res.warnings = std::move(st.warnings);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float max_count = static_cast<float>((1 << st.bit_depth) - 1);
    // Statistics before erosion: each reason once per pixel.
    res.stats.pixels = res.reject.size();
    for (std::uint8_t r : res.reject.data) {
      if (r & kRejectLowModulation) ++res.stats.low_modulation;
      if (r & kRejectClipped) ++res.stats.clipped;
      if (r & kRejectOrder) ++res.stats.order_errors;
    }
    erode_valid(res.reject, st.options.erode_px, res.stats);
    for (std::size_t p = 0; p < res.reject.size(); ++p) {
      if (res.reject.data[p]) {
        res.u.data[p] = res.v.data[p] = res.sigma_u.data[p] = res.sigma_v.data[p] = nan;
      } else {
        ++res.stats.valid;
      }
      res.modulation.data[p] /= max_count;
    }
    if (st.options.periodic_correction && !st.options.fuse_periods)
      for (int a = 0; a < 2; ++a) {
        const State::Group& g = st.groups[st.last_group[a]];
        (void)correct_periodic_error(a == 0 ? res.u : res.v, g.period, g.steps);
      }
    // After the periodic correction: the fits read corrected coordinates.
    EdgeExtensionOptions ext;
    ext.rings = std::min(st.options.extend_px, st.options.erode_px - 1);
    (void)extend_to_edges(res, ext);
    return res;
  });
}

std::size_t SequenceDecoder::frames_held() const { return s_ ? s_->held : 0; }
std::size_t SequenceDecoder::peak_frames_held() const { return s_ ? s_->peak_held : 0; }

// ---------------------------------------------------------------------------
// decode(): the same decoder, every frame at once.

namespace {

Expected<DecodeResult> decode_unguarded(std::span<const CapturedFrame> frames, int bit_depth, int screen_width_px,
                                        int screen_height_px, const DecodeOptions& options) {
  if (frames.empty()) return invalid("frames", "no frames given");
  if (bit_depth < 1 || bit_depth > 16) return invalid("bit_depth", "must be 1..16");
  PMD_TRY(validate(options));
  PMD_TRY(check_frame_sizes(frames));
  std::vector<FringeFrame> plan;
  plan.reserve(frames.size());
  for (const CapturedFrame& f : frames) plan.push_back(f.shown);
  PMD_TRY_ASSIGN(SequenceDecoder d, SequenceDecoder::create(plan, bit_depth, screen_width_px, screen_height_px, options));
  for (std::size_t k = 0; k < frames.size(); ++k) PMD_TRY(d.add_deferred(k, frames[k].image));
  return d.finish();
}

}  // namespace

Expected<DecodeResult> decode(std::span<const CapturedFrame> frames, int bit_depth, int screen_width_px,
                              int screen_height_px, const DecodeOptions& options) {
  return catch_bad_alloc("frames", [&] { return decode_unguarded(frames, bit_depth, screen_width_px, screen_height_px, options); });
}

}  // namespace pmd
