// Fringe patterns as shown on the panel (DESIGN.md "Fringes"): for axis a
// in {u, v}, period T (screen px) and step n of N, the intended display
// value is  mean + amp*cos(2*pi*a/T + 2*pi*n/N)  (0..1 of full scale,
// linear light). The panel applies its gamma to the 8-bit code it is sent,
// so the generator pre-compensates: code = round(255 * value^(1/gamma)).
#pragma once

#include <cstdint>
#include <string>
#include <span>
#include <vector>

#include "base/status.hpp"

namespace pmd {

enum class Axis : char { kU = 'u', kV = 'v' };

inline char to_char(Axis a) { return static_cast<char>(a); }

// One displayed frame.
struct FringeFrame {
  Axis axis = Axis::kU;
  double period_px = 32;
  int step = 0;
  int steps = 8;
  double mean = 0.5;
  double amp = 0.45;

  double phase_shift() const;  // 2*pi*step/steps
  // Intended linear display value at screen coordinate a (continuous).
  double value(double a) const;
};

// A whole measurement sequence: every (axis, period, step).
struct FringeSequence {
  std::vector<double> periods_u_px;  // coarsest first is customary, any order accepted
  std::vector<double> periods_v_px;
  int steps = 8;
  double mean = 0.5;
  double amp = 0.45;

  std::vector<FringeFrame> frames() const;
};

// The default sequence for a panel: three periods per axis, 8 steps; the
// coarsest period exceeds the panel by a margin so that no pixel sits on
// the phase wrap, the finest is 32 px (paper section 6.3).
FringeSequence default_sequence(int width_px, int height_px);

// Checks 3 <= steps <= limits::kMaxSteps, at most limits::kMaxFrames frames,
// mean/amp inside 0..1, periods inside limits::kMinPeriodPx..kMaxPeriodPx,
// and that for each axis the coarsest period covers the panel extent.
Status validate(const FringeSequence& seq, int width_px, int height_px);

// Why a period is outside limits::kMinPeriodPx..kMaxPeriodPx (for the
// error of whoever names the field).
std::string period_problem(double period_px);

// 8-bit codes along the pattern's axis for display pixels 0..extent-1
// (the pattern is constant along the other axis), gamma pre-compensated.
std::vector<std::uint8_t> pattern_profile(const FringeFrame& f, int extent_px, double gamma);

// The full panel image (row-major, height rows of width), for the display.
std::vector<std::uint8_t> pattern_image(const FringeFrame& f, int width_px, int height_px, double gamma);
// The same into `out` (width x height bytes, reused from pattern to
// pattern: a capture makes 48 panels of 8 MB, and fresh memory costs its
// page faults).
void fill_pattern_image(const FringeFrame& f, int width_px, int height_px, double gamma, std::span<std::uint8_t> out);

// Paper section 6.3, eqs. 19 and 21: the largest phase error (rad) that a
// rear-interface reflection of relative modulation m2_over_m1 adds for a
// layer of thickness h_mm, a period of period_px screen pixels and a panel
// pitch of pitch_mm.
double parasitic_phase_error_rad(double h_mm, double period_px, double pitch_mm, double m2_over_m1);

// Section 6.3's rule: parasitic reflections are negligible for periods of at
// least this many screen pixels. Returns one warning per shorter period.
inline constexpr double kMinSafePeriodPx = 32.0;
std::vector<std::string> period_rule_warnings(const FringeSequence& seq);

}  // namespace pmd
