#include "metrology/fringe/decode.hpp"
#include "metrology/fringe/decode_kernels.hpp"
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

namespace pmd {

namespace {
constexpr float kTwoPi = 2.0f * std::numbers::pi_v<float>;

// cos and sin of the N phase shifts, 2 pi n / N.
struct Shifts {
  std::vector<float> cosd, sind;
  explicit Shifts(std::size_t N) : cosd(N), sind(N) {
    for (std::size_t n = 0; n < N; ++n) {
      const double d = 2.0 * std::numbers::pi * static_cast<double>(n) / static_cast<double>(N);
      cosd[n] = static_cast<float>(std::cos(d));
      sind[n] = static_cast<float>(std::sin(d));
    }
  }
};

}  // namespace

float fast_atan2(float y, float x) { return decode_kernels::atan2(y, x); }

PhaseMap decode_phase(std::span<const Image<std::uint16_t>* const> steps, int max_count, decode_kernels::Isa isa) {
  const int W = steps.front()->width, H = steps.front()->height;
  PhaseMap out{Image<float>(W, H), Image<float>(W, H), Image<float>(W, H), Image<float>(W, H),
               Image<std::uint8_t>(W, H)};
  const Shifts shifts(steps.size());
  decode_kernels::Group g;
  g.steps = static_cast<int>(steps.size());
  g.cosd = shifts.cosd.data();
  g.sind = shifts.sind.data();
  g.max_count = static_cast<float>(max_count);
  std::vector<const std::uint16_t*> rows(steps.size());
  for (int y = 0; y < H; ++y) {
    for (std::size_t n = 0; n < steps.size(); ++n) rows[n] = steps[n]->data.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(W);
    const std::size_t off = static_cast<std::size_t>(y) * static_cast<std::size_t>(W);
    decode_kernels::phase(isa, rows.data(), g,
                       {out.phase.data.data() + off, out.modulation.data.data() + off, out.background.data.data() + off,
                        out.noise.data.data() + off, out.clipped.data.data() + off},
                       W);
  }
  return out;
}

namespace {

// band(0) .. band(bands - 1), through the caller's parallel_for when there
// is more than one.
void run_bands(const DecodeOptions& o, int bands, const std::function<void(int)>& band) {
  if (bands > 1 && o.parallel_for) {
    o.parallel_for(bands, band);
  } else {
    for (int b = 0; b < bands; ++b) band(b);
  }
}

// The valid set (reject == 0) eroded by r pixels (square element). The
// image border does not erode: a pixel there saw the wafer as well as any
// other. Empty when r is 0.
Image<std::uint8_t> eroded_valid(const Image<std::uint8_t>& reject, int r) {
  if (r <= 0) return {};
  Image<std::uint8_t> valid(reject.width, reject.height);
  for (std::size_t p = 0; p < valid.size(); ++p) valid.data[p] = reject.data[p] == 0 ? 1 : 0;
  return erode(valid, r, Border::kValid);
}

// One pass over the map after the unwrapping: marks the pixels the erosion
// removed (kRejectEroded), counts every reason once per pixel, sets the
// coordinates of rejected pixels to NaN and the modulation to a fraction of
// full scale. Branch-free per pixel so it vectorises; the counts are
// summed per row in 32 bits.
void finish_pixels(DecodeResult& res, const Image<std::uint8_t>& kept, float max_count, int y0, int y1, DecodeStats& stats) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::size_t w = static_cast<std::size_t>(res.reject.width);
  for (int y = y0; y < y1; ++y) {
    const std::size_t off = static_cast<std::size_t>(y) * w;
    std::uint8_t* __restrict rej = res.reject.data.data() + off;
    const std::uint8_t* __restrict keep = kept.data.empty() ? nullptr : kept.data.data() + off;
    float* __restrict u = res.u.data.data() + off;
    float* __restrict v = res.v.data.data() + off;
    float* __restrict su = res.sigma_u.data.data() + off;
    float* __restrict sv = res.sigma_v.data.data() + off;
    float* __restrict mod = res.modulation.data.data() + off;
    std::uint32_t low = 0, clipped = 0, order = 0, eroded = 0, valid = 0;
    for (std::size_t x = 0; x < w; ++x) {
      const std::uint32_t r0 = rej[x];
      const std::uint32_t er = keep ? static_cast<std::uint32_t>(r0 == 0 && keep[x] == 0) : 0u;
      const std::uint32_t r = er ? std::uint32_t{kRejectEroded} : r0;
      rej[x] = static_cast<std::uint8_t>(r);
      low += r & kRejectLowModulation;
      clipped += (r & kRejectClipped) >> 1;
      order += (r & kRejectOrder) >> 2;
      eroded += er;
      valid += r == 0 ? 1u : 0u;
      u[x] = r ? nan : u[x];
      v[x] = r ? nan : v[x];
      su[x] = r ? nan : su[x];
      sv[x] = r ? nan : sv[x];
      mod[x] /= max_count;
    }
    stats.low_modulation += low;
    stats.clipped += clipped;
    stats.order_errors += order;
    stats.eroded += eroded;
    stats.valid += valid;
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
double correct_periodic_error(Image<float>& c, double T, int N, const DecodeOptions& o) {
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
  // The sampled lines, each contiguous: rows in place, columns copied out
  // row by row (reading down a column would miss the cache at every pixel).
  const int sampled = (lines + stride - 1) / stride;
  std::vector<float> columns;
  if (!along_x) {
    columns.resize(static_cast<std::size_t>(sampled) * static_cast<std::size_t>(H));
    for (int y = 0; y < H; ++y)
      for (int j = 0; j < sampled; ++j)
        columns[static_cast<std::size_t>(j) * static_cast<std::size_t>(H) + static_cast<std::size_t>(y)] = c(j * stride, y);
  }
  std::vector<double> fits(static_cast<std::size_t>(len));
  for (int j = 0; j < sampled; ++j) {
    const float* line = along_x ? c.data.data() + static_cast<std::size_t>(j * stride) * static_cast<std::size_t>(W)
                                : columns.data() + static_cast<std::size_t>(j) * static_cast<std::size_t>(H);
    // The local quadratic at every centre, tap by tap so the loop runs
    // over centres (and vectorises); each centre's sum still adds its taps
    // in order. A window with a NaN gives NaN and is not used below.
    const int centres = len - 2 * kHalf;
    if (centres <= 0) continue;
    std::fill(fits.begin(), fits.begin() + centres, 0.0);
    for (int k = -kHalf; k <= kHalf; ++k) {
      const double wkk = wk[k + kHalf];
      const float* src = line + kHalf + k;
      double* __restrict dst = fits.data();
      for (int i = 0; i < centres; ++i) dst[i] += wkk * src[i];
    }
    // Finite samples in a row so far: a window is whole when its last
    // 2 kHalf + 1 samples are finite.
    int run = 0;
    for (int i = 0; i < len; ++i) {
      run = std::isfinite(line[i]) ? run + 1 : 0;
      if (run < 2 * kHalf + 1) continue;
      const int centre = i - kHalf;
      const double fit = fits[static_cast<std::size_t>(centre - kHalf)];
      const double v = line[centre];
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
  const decode_kernels::Isa isa = o.instruction_set.value_or(decode_kernels::widest());
  const int bands = std::max(1, std::min(o.parallel_tasks, H));
  run_bands(o, bands, [&](int band) {
    const std::size_t p0 = c.data.size() * static_cast<std::size_t>(band) / static_cast<std::size_t>(bands);
    const std::size_t p1 = c.data.size() * static_cast<std::size_t>(band + 1) / static_cast<std::size_t>(bands);
    decode_kernels::subtract_periodic(isa, c.data.data() + p0, p1 - p0, lut.data(), kBins, inv_P);
  });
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
  if (o.parallel_tasks < 1 || o.parallel_tasks > 64)
    return invalid("parallel_tasks", std::to_string(o.parallel_tasks) + " is outside 1..64");
  if (o.parallel_tasks > 1 && !o.parallel_for)
    return invalid("parallel_for", "parallel_tasks " + std::to_string(o.parallel_tasks) + " needs a parallel_for to run them");
  if (o.instruction_set && !decode_kernels::is_supported(*o.instruction_set))
    return invalid("instruction_set", std::string(decode_kernels::name(*o.instruction_set)) + " is not supported by this CPU");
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
// row: for each row, each group's phase, its step of the temporal
// unwrapping and, after an axis's finest period, that axis's coordinate
// (decode_kernels::fold). The coarsest period is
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
  // Bands of rows, each with its own row of every per-row estimate.
  const int bands = std::max(1, std::min(options.parallel_tasks, H));
  for (int a = 0; a < 2; ++a) {
    AxisState& st = axis[a];
    if (in_run(first_group[a])) {
      st.full = !in_run(last_group[a]);
      const std::size_t size = st.full ? n : w * static_cast<std::size_t>(bands);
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
  // Each group's constants, once per fold.
  std::vector<Shifts> shifts;
  std::vector<decode_kernels::Group> kernel;
  for (std::size_t g = next; g < end; ++g) {
    const Group& grp = groups[g];
    const int a = grp.axis == Axis::kU ? 0 : 1;
    shifts.emplace_back(grp.frames.size());
    decode_kernels::Group k;
    k.steps = grp.steps;
    k.max_count = static_cast<float>(max_count);
    k.period = static_cast<float>(grp.period);
    k.noise_gain = k.period / kTwoPi * std::sqrt(2.0f / static_cast<float>(grp.steps));
    k.first = g == first_group[a];
    k.last = g == last_group[a];
    // The coarsest period is never ambiguous.
    k.order_residual = k.first ? std::numeric_limits<float>::infinity() : static_cast<float>(options.max_order_residual);
    // Only the finest period makes the coordinate unless fuse_periods:
    // the coarser ones pick its order. Their (B/T)^2 weight (1.4 % for
    // 271 px against 32 px) suits white noise, but their systematic error
    // (the panel's 8-bit levels: 0.07 px RMS at 271 px) is T/32 times the
    // finest's in px, and through that weight it was the largest
    // structured error of the fused coordinate (docs/decisions.md).
    k.weight_scale = (options.fuse_periods || k.last) ? 1.0f : 0.0f;
    k.start = 0.5f * static_cast<float>(a == 0 ? screen_w : screen_h);
    k.min_modulation = min_mod;
    kernel.push_back(k);
  }
  for (std::size_t g = next; g < end; ++g) {
    kernel[g - next].cosd = shifts[g - next].cosd.data();
    kernel[g - next].sind = shifts[g - next].sind.data();
  }
  const decode_kernels::Isa isa = options.instruction_set.value_or(decode_kernels::widest());
  auto fold_band = [&](int band) {
    std::vector<const std::uint16_t*> rows(limits::kMaxSteps);
    const int y0 = static_cast<int>(static_cast<long long>(H) * band / bands);
    const int y1 = static_cast<int>(static_cast<long long>(H) * (band + 1) / bands);
    for (int y = y0; y < y1; ++y) {
      const std::size_t off = static_cast<std::size_t>(y) * w;
      for (std::size_t g = next; g < end; ++g) {
        const Group& grp = groups[g];
        const int a = grp.axis == Axis::kU ? 0 : 1;
        AxisState& st = axis[a];
        const std::size_t so = st.full ? off : static_cast<std::size_t>(band) * w;
        decode_kernels::AxisRow r{st.prev.data() + so, st.sum_w.data() + so, st.sum_wu.data() + so, st.sum_w2s2.data() + so,
                                  st.bad.data() + so, res.modulation.data.data() + off};
        if (g == last_group[a]) {
          r.reject = res.reject.data.data() + off;
          r.coord = (a == 0 ? res.u : res.v).data.data() + off;
          r.sigma = (a == 0 ? res.sigma_u : res.sigma_v).data.data() + off;
        }
        for (std::size_t k = 0; k < grp.frames.size(); ++k) rows[k] = grp.frames[k].row(y);
        decode_kernels::fold(isa, rows.data(), kernel[g - next], r, W);
      }
    }
  };
  run_bands(options, bands, fold_band);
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
    const float max_count = static_cast<float>((1 << st.bit_depth) - 1);
    // The reasons are counted after the erosion: it only marks pixels
    // that had none.
    res.stats.pixels = res.reject.size();
    const Image<std::uint8_t> kept = eroded_valid(res.reject, st.options.erode_px);
    const int bands = std::max(1, std::min(st.options.parallel_tasks, res.reject.height));
    std::vector<DecodeStats> counts(static_cast<std::size_t>(bands));
    run_bands(st.options, bands, [&](int b) {
      finish_pixels(res, kept, max_count, static_cast<int>(static_cast<long long>(res.reject.height) * b / bands),
                    static_cast<int>(static_cast<long long>(res.reject.height) * (b + 1) / bands), counts[static_cast<std::size_t>(b)]);
    });
    for (const DecodeStats& c : counts) {
      res.stats.low_modulation += c.low_modulation;
      res.stats.clipped += c.clipped;
      res.stats.order_errors += c.order_errors;
      res.stats.eroded += c.eroded;
      res.stats.valid += c.valid;
    }
    if (st.options.periodic_correction && !st.options.fuse_periods)
      for (int a = 0; a < 2; ++a) {
        const State::Group& g = st.groups[st.last_group[a]];
        (void)correct_periodic_error(a == 0 ? res.u : res.v, g.period, g.steps, st.options);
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
