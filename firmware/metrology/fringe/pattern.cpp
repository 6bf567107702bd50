#include "metrology/fringe/pattern.hpp"

#include <algorithm>
#include <stdexcept>
#include <cmath>
#include <numbers>
#include <sstream>

#include "metrology/core/limits.hpp"

namespace pmd {

double FringeFrame::phase_shift() const { return 2.0 * std::numbers::pi * step / steps; }

double FringeFrame::value(double a) const {
  return mean + amp * std::cos(2.0 * std::numbers::pi * a / period_px + phase_shift());
}

std::vector<FringeFrame> FringeSequence::frames() const {
  std::vector<FringeFrame> out;
  for (Axis axis : {Axis::kU, Axis::kV})
    for (double T : axis == Axis::kU ? periods_u_px : periods_v_px)
      for (int n = 0; n < steps; ++n) out.push_back({axis, T, n, steps, mean, amp});
  return out;
}

FringeSequence default_sequence(int width_px, int height_px) {
  // Coarse period 1/16 larger than the panel: the phase of a pixel at the
  // panel edge stays a safe distance from the 2*pi wrap. Middle period is
  // chosen so each step of the ladder multiplies by <= 16, which keeps the
  // order decision robust at 1 % intensity noise.
  auto ladder = [](int extent) {
    const double coarse = std::ceil(extent * 17.0 / 16.0);
    return std::vector<double>{coarse, std::max(32.0, std::round(std::sqrt(coarse * 32.0))), 32.0};
  };
  return FringeSequence{ladder(width_px), ladder(height_px), 8, 0.5, 0.45};
}

std::string period_problem(double period_px) {
  std::ostringstream os;
  os << "period " << period_px << " px is outside " << limits::kMinPeriodPx << ".." << limits::kMaxPeriodPx
     << " px (a panel cannot show less than 2 px; the unwrapping is exact in float below 2^22)";
  return os.str();
}

Status validate(const FringeSequence& seq, int width_px, int height_px) {
  if (seq.steps < 3) return invalid("steps", "phase shifting needs at least 3 steps, got " + std::to_string(seq.steps));
  if (seq.steps > limits::kMaxSteps)
    return invalid("steps", std::to_string(seq.steps) + " steps is above the limit of " +
                                std::to_string(limits::kMaxSteps));
  const std::size_t frames = (seq.periods_u_px.size() + seq.periods_v_px.size()) * static_cast<std::size_t>(seq.steps);
  if (frames > limits::kMaxFrames)
    return invalid("steps", "the sequence has " + std::to_string(frames) + " frames, above the limit of " +
                                std::to_string(limits::kMaxFrames));
  if (!(seq.amp > 0) || seq.mean - seq.amp < 0 || seq.mean + seq.amp > 1)
    return invalid("amp", "mean +- amp must stay inside 0..1 with amp > 0");
  for (Axis axis : {Axis::kU, Axis::kV}) {
    const auto& periods = axis == Axis::kU ? seq.periods_u_px : seq.periods_v_px;
    const std::string field = std::string("periods_") + to_char(axis) + "_px";
    if (periods.empty()) return invalid(field, "needs at least one period");
    for (double T : periods)
      if (!(T >= limits::kMinPeriodPx && T <= limits::kMaxPeriodPx))
        return invalid(field, period_problem(T));
    const double extent = axis == Axis::kU ? width_px : height_px;
    const double coarsest = *std::max_element(periods.begin(), periods.end());
    if (coarsest < extent) {
      std::ostringstream os;
      os << "coarsest period " << coarsest << " px is shorter than the screen (" << extent
         << " px); absolute coordinates need one period covering the screen";
      return invalid(field, os.str());
    }
  }
  return Status::Ok();
}

std::vector<std::uint8_t> pattern_profile(const FringeFrame& f, int extent_px, double gamma) {
  std::vector<std::uint8_t> out(static_cast<std::size_t>(std::max(extent_px, 0)));
  for (int a = 0; a < extent_px; ++a) {
    const double linear = std::clamp(f.value(a), 0.0, 1.0);
    out[static_cast<std::size_t>(a)] = static_cast<std::uint8_t>(std::lround(255.0 * std::pow(linear, 1.0 / gamma)));
  }
  return out;
}

std::vector<std::uint8_t> pattern_image(const FringeFrame& f, int width_px, int height_px, double gamma) {
  std::vector<std::uint8_t> img(static_cast<std::size_t>(width_px) * static_cast<std::size_t>(height_px));
  fill_pattern_image(f, width_px, height_px, gamma, img);
  return img;
}

void fill_pattern_image(const FringeFrame& f, int width_px, int height_px, double gamma, std::span<std::uint8_t> out) {
  const auto w = static_cast<std::size_t>(width_px);
  const auto h = static_cast<std::size_t>(height_px);
  if (out.size() < w * h) throw std::invalid_argument("fill_pattern_image: buffer smaller than the panel");
  // Constant along one axis: a u pattern is one row repeated, a v pattern
  // one value per row: a row copy or fill runs at memory speed, where a
  // per-pixel lookup of the profile would not.
  if (f.axis == Axis::kU) {
    const auto row = pattern_profile(f, width_px, gamma);
    for (std::size_t y = 0; y < h; ++y) std::copy_n(row.data(), w, out.data() + y * w);
  } else {
    const auto column = pattern_profile(f, height_px, gamma);
    for (std::size_t y = 0; y < h; ++y) std::fill_n(out.data() + y * w, w, column[y]);
  }
}

double parasitic_phase_error_rad(double h_mm, double period_px, double pitch_mm, double m2_over_m1) {
  // Eq. 19: the rear reflection is displaced by at most 2h on the screen.
  const double dphi = std::min(4.0 * std::numbers::pi * h_mm / (period_px * pitch_mm), std::numbers::pi);
  // Eq. 21 with M1 = 1, M2 = m2_over_m1, maximised over displacements up to
  // that bound: delta(x) peaks at cos x = -M2 (value asin M2) and grows
  // monotonically before it.
  const double m = std::clamp(m2_over_m1, 0.0, 1.0);
  if (m < 1.0 && dphi >= std::acos(-m)) return std::asin(m);
  return std::atan2(m * std::sin(dphi), 1.0 + m * std::cos(dphi));
}

std::vector<std::string> period_rule_warnings(const FringeSequence& seq) {
  std::vector<std::string> out;
  for (Axis axis : {Axis::kU, Axis::kV})
    for (double T : axis == Axis::kU ? seq.periods_u_px : seq.periods_v_px)
      if (T < kMinSafePeriodPx) {
        std::ostringstream os;
        os << "periods_" << to_char(axis) << "_px: period " << T << " px is below " << kMinSafePeriodPx
           << " px; rear-surface (parasitic) reflections may bias the phase (paper section 6.3)";
        out.push_back(os.str());
      }
  return out;
}

}  // namespace pmd
