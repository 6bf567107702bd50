#include "metrology/fringe/decode.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <utility>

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

// One step's contribution to the per-pixel sums of a row.
void accumulate(const std::uint16_t* __restrict r, const std::uint16_t* __restrict r0, float cn, float sn, int W,
                float* __restrict c, float* __restrict s, float* __restrict a, float* __restrict q,
                std::uint16_t* __restrict lo, std::uint16_t* __restrict hi) {
  for (int x = 0; x < W; ++x) {
    const float d = static_cast<float>(r[x]) - static_cast<float>(r0[x]);
    c[x] += d * cn;
    s[x] += d * sn;
    a[x] += d;
    q[x] += d * d;
    lo[x] = std::min(lo[x], r[x]);
    hi[x] = std::max(hi[x], r[x]);
  }
}

// Phase, modulation, background and residual noise of a row from its sums.
void finish(const float* __restrict c, const float* __restrict s, const float* __restrict a,
            const float* __restrict q, const std::uint16_t* __restrict lo, const std::uint16_t* __restrict hi,
            const std::uint16_t* __restrict r0, float fN, std::uint16_t max_count, int W, float* __restrict ph,
            float* __restrict md, float* __restrict bg, float* __restrict ns, std::uint8_t* __restrict cl) {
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
    cl[x] = static_cast<std::uint8_t>((lo[x] == 0) | (hi[x] >= max_count));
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
  std::vector<std::uint16_t> lo, hi;
  // Outputs for the current row.
  std::vector<float> phase, modulation, background, noise;
  std::vector<std::uint8_t> clipped;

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

  void run(const Image<std::uint16_t>* const* steps, int y, std::uint16_t max_count) {
    const int W = steps[0]->width;
    const std::size_t off = static_cast<std::size_t>(y) * static_cast<std::size_t>(W);
    const std::uint16_t* r0 = steps[0]->data.data() + off;
    float* __restrict c_ = C.data();
    float* __restrict s_ = S.data();
    float* __restrict a_ = A.data();
    float* __restrict q_ = Q.data();
    std::uint16_t* __restrict lo_ = lo.data();
    std::uint16_t* __restrict hi_ = hi.data();
    std::fill(C.begin(), C.end(), 0.0f);
    std::fill(S.begin(), S.end(), 0.0f);
    std::fill(A.begin(), A.end(), 0.0f);
    std::fill(Q.begin(), Q.end(), 0.0f);
    std::copy(r0, r0 + W, lo.begin());
    std::copy(r0, r0 + W, hi.begin());
    // Intensities are shifted by the first step's value so that the sum of
    // squares stays small enough in float for the residual; the shift does
    // not change C and S because the shifts d_n are equally spaced.
    for (std::size_t n = 0; n < N; ++n) {
      const std::uint16_t* __restrict r = steps[n]->data.data() + off;
      accumulate(r, r0, cosd[n], sind[n], W, c_, s_, a_, q_, lo_, hi_);
    }
    finish(c_, s_, a_, q_, lo_, hi_, r0, static_cast<float>(N), max_count, W, phase.data(), modulation.data(),
           background.data(), noise.data(), clipped.data());
  }
};

}  // namespace

PhaseMap decode_phase(std::span<const Image<std::uint16_t>* const> steps, int max_count) {
  const int W = steps.front()->width, H = steps.front()->height;
  PhaseMap out{Image<float>(W, H), Image<float>(W, H), Image<float>(W, H), Image<float>(W, H),
               Image<std::uint8_t>(W, H)};
  RowDecoder row(steps.size(), W);
  for (int y = 0; y < H; ++y) {
    row.run(steps.data(), y, static_cast<std::uint16_t>(max_count));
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

struct Group {
  Axis axis;
  double period;
  int steps;
  std::vector<const Image<std::uint16_t>*> frames;  // index = step
};

// Erodes the valid set (reject == 0) by r pixels (square element).
void erode(Image<std::uint8_t>& reject, int r, DecodeStats& stats) {
  if (r <= 0) return;
  const int W = reject.width, H = reject.height;
  // Distance to the nearest rejected pixel along rows, then columns,
  // capped at r + 1: a separable Chebyshev erosion.
  Image<std::uint8_t> row_ok(W, H, 0);
  for (int y = 0; y < H; ++y) {
    int run = r + 1;
    std::vector<int> left(static_cast<std::size_t>(W));
    for (int x = 0; x < W; ++x) {
      run = reject(x, y) ? 0 : std::min(run + 1, r + 1);
      left[static_cast<std::size_t>(x)] = run;
    }
    run = r + 1;
    for (int x = W - 1; x >= 0; --x) {
      run = reject(x, y) ? 0 : std::min(run + 1, r + 1);
      row_ok(x, y) = (std::min(run, left[static_cast<std::size_t>(x)]) > r) ? 1 : 0;
    }
  }
  for (int x = 0; x < W; ++x) {
    int run = r + 1;
    std::vector<int> up(static_cast<std::size_t>(H));
    for (int y = 0; y < H; ++y) {
      run = row_ok(x, y) ? std::min(run + 1, r + 1) : 0;
      up[static_cast<std::size_t>(y)] = run;
    }
    run = r + 1;
    for (int y = H - 1; y >= 0; --y) {
      run = row_ok(x, y) ? std::min(run + 1, r + 1) : 0;
      const bool ok = std::min(run, up[static_cast<std::size_t>(y)]) > r;
      if (!ok && reject(x, y) == 0) {
        reject(x, y) = kRejectEroded;
        ++stats.eroded;
      }
    }
  }
}

}  // namespace

Expected<DecodeResult> decode(std::span<const CapturedFrame> frames, int bit_depth, int screen_width_px,
                              int screen_height_px, const DecodeOptions& options) {
  if (frames.empty()) return invalid("frames", "no frames given");
  if (bit_depth < 1 || bit_depth > 16) return invalid("bit_depth", "must be 1..16");
  const Image<std::uint16_t>* first = frames[0].image;
  if (!first || first->size() == 0) return invalid("frames[0]", "empty image");
  const int W = first->width, H = first->height;

  std::map<std::pair<char, double>, Group> groups;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const CapturedFrame& f = frames[i];
    const std::string field = "frames[" + std::to_string(i) + "]";
    if (!f.image || f.image->width != W || f.image->height != H)
      return invalid(field + ".file", "image size differs from frames[0] (" + std::to_string(W) + "x" +
                                          std::to_string(H) + ")");
    if (f.shown.axis != Axis::kU && f.shown.axis != Axis::kV) return invalid(field + ".axis", "must be \"u\" or \"v\"");
    if (!(f.shown.period_px > 0)) return invalid(field + ".period_px", "must be > 0");
    if (f.shown.steps < 3)
      return invalid(field + ".steps", "phase shifting needs at least 3 steps, got " + std::to_string(f.shown.steps));
    if (f.shown.step < 0 || f.shown.step >= f.shown.steps)
      return invalid(field + ".step", "must be in 0.." + std::to_string(f.shown.steps - 1));
    Group& g = groups[{to_char(f.shown.axis), f.shown.period_px}];
    if (g.frames.empty()) {
      g = Group{f.shown.axis, f.shown.period_px, f.shown.steps,
                std::vector<const Image<std::uint16_t>*>(static_cast<std::size_t>(f.shown.steps), nullptr)};
    }
    if (f.shown.steps != g.steps) return invalid(field + ".steps", "differs from other frames of the same period");
    auto& slot = g.frames[static_cast<std::size_t>(f.shown.step)];
    if (slot) return invalid(field + ".step", "step " + std::to_string(f.shown.step) + " appears twice");
    slot = f.image;
  }

  // Per axis, the groups from coarsest to finest.
  std::vector<Group*> axes[2];
  FringeSequence seq;
  for (auto& [key, g] : groups) {
    for (std::size_t n = 0; n < g.frames.size(); ++n)
      if (!g.frames[n])
        return invalid("steps", std::string("axis ") + key.first + " period " + std::to_string(g.period) +
                                    ": step " + std::to_string(n) + " is missing");
    axes[g.axis == Axis::kU ? 0 : 1].push_back(&g);
    (g.axis == Axis::kU ? seq.periods_u_px : seq.periods_v_px).push_back(g.period);
  }
  for (int a = 0; a < 2; ++a) {
    const char name = a == 0 ? 'u' : 'v';
    if (axes[a].empty()) return invalid("axis", std::string("no frames for axis ") + name);
    std::sort(axes[a].begin(), axes[a].end(), [](const Group* l, const Group* r) { return l->period > r->period; });
    const double extent = a == 0 ? screen_width_px : screen_height_px;
    if (axes[a].front()->period < extent)
      return invalid("period_px", std::string("coarsest ") + name + " period " + std::to_string(axes[a].front()->period) +
                                      " px is shorter than the screen (" + std::to_string(static_cast<int>(extent)) +
                                      " px), so its phase is not absolute");
  }

  DecodeResult res;
  res.warnings = period_rule_warnings(seq);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  res.u = Image<float>(W, H, nan);
  res.v = Image<float>(W, H, nan);
  res.sigma_u = Image<float>(W, H, nan);
  res.sigma_v = Image<float>(W, H, nan);
  res.modulation = Image<float>(W, H, std::numeric_limits<float>::infinity());
  res.reject = Image<std::uint8_t>(W, H, 0);
  const float max_count = static_cast<float>((1 << bit_depth) - 1);
  const float min_mod = static_cast<float>(options.min_modulation_fs) * max_count;
  const float max_resid = static_cast<float>(options.max_order_residual);

  std::vector<RowDecoder> rows[2];
  for (int a = 0; a < 2; ++a)
    for (const Group* g : axes[a]) rows[a].emplace_back(g->frames.size(), W);
  const auto maxc = static_cast<std::uint16_t>(max_count);

  for (int y = 0; y < H; ++y) {
    const std::size_t off = static_cast<std::size_t>(y) * static_cast<std::size_t>(W);
    float* mod_row = res.modulation.data.data() + off;
    std::uint8_t* rej_row = res.reject.data.data() + off;
    for (int a = 0; a < 2; ++a) {
      const std::size_t K = axes[a].size();
      for (std::size_t k = 0; k < K; ++k) rows[a][k].run(axes[a][k]->frames.data(), y, maxc);
      const float extent = static_cast<float>(a == 0 ? screen_width_px : screen_height_px);
      float* coord = (a == 0 ? res.u : res.v).data.data() + off;
      float* sigma = (a == 0 ? res.sigma_u : res.sigma_v).data.data() + off;
      for (int x = 0; x < W; ++x) {
        const auto i = static_cast<std::size_t>(x);
        std::uint8_t bad = 0;
        float minB = mod_row[x];
        float sum_w = 0, sum_wu = 0, sum_w2s2 = 0, prev = 0;
        for (std::size_t k = 0; k < K; ++k) {
          const RowDecoder& r = rows[a][k];
          const float B = r.modulation[i];
          minB = std::min(minB, B);
          bad = static_cast<std::uint8_t>(bad | (r.clipped[i] ? kRejectClipped : 0));
          const float T = static_cast<float>(axes[a][k]->period);
          const float frac = T * r.phase[i] / kTwoPi;
          float uk;
          if (k == 0) {
            // The coarsest period is absolute; take the representative
            // nearest the screen centre, so the wrap falls off the panel.
            uk = frac + T * std::round((0.5f * extent - frac) / T);
          } else {
            const float orders = (prev - frac) / T;
            const float m = std::round(orders);
            bad = static_cast<std::uint8_t>(bad | (std::fabs(orders - m) > max_resid ? kRejectOrder : 0));
            uk = frac + m * T;
          }
          prev = uk;
          // Inverse-variance weights: sigma_k is proportional to T/B.
          const float w = (B / T) * (B / T);
          const float sk = T / kTwoPi * std::sqrt(2.0f / static_cast<float>(r.N)) * r.noise[i] / B;
          sum_w += w;
          sum_wu += w * uk;
          sum_w2s2 += w * w * sk * sk;
        }
        bad = static_cast<std::uint8_t>(bad | (minB < min_mod ? kRejectLowModulation : 0));
        mod_row[x] = minB;
        // Low modulation makes the order test meaningless: report it alone.
        if (bad & kRejectLowModulation) bad = static_cast<std::uint8_t>(bad & ~kRejectOrder);
        rej_row[x] = static_cast<std::uint8_t>(rej_row[x] | bad);
        coord[x] = sum_wu / sum_w;
        sigma[x] = std::sqrt(sum_w2s2) / sum_w;
      }
    }
  }

  // Statistics before erosion: each reason once per pixel.
  res.stats.pixels = res.reject.size();
  for (std::uint8_t r : res.reject.data) {
    if (r & kRejectLowModulation) ++res.stats.low_modulation;
    if (r & kRejectClipped) ++res.stats.clipped;
    if (r & kRejectOrder) ++res.stats.order_errors;
  }
  erode(res.reject, options.erode_px, res.stats);
  for (std::size_t p = 0; p < res.reject.size(); ++p) {
    if (res.reject.data[p]) {
      res.u.data[p] = res.v.data[p] = res.sigma_u.data[p] = res.sigma_v.data[p] = nan;
    } else {
      ++res.stats.valid;
    }
    res.modulation.data[p] /= max_count;
  }
  return res;
}

}  // namespace pmd
