// The LCD that shows the fringe patterns. A pattern counts as shown only
// when the display controller has scanned it out: show() returns the time
// of the vertical blank at which the new buffer went on the panel (the
// page-flip event), so the sequencer can wait its settle time from there.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "base/status.hpp"

namespace pmd::hal {

struct DisplayMode {
  int width = 0, height = 0;
  double refresh_hz = 0;
  bool preferred = false;  // the panel's own preferred mode (EDID)
  std::string name;        // "1920x1080"
};

struct DisplayOutput {
  std::string name;  // connector: "HDMI-A-1", "Virtual-1"
  bool connected = false;
  std::vector<DisplayMode> modes;
};

// An 8-bit grey image, row-major; stride in bytes (>= width).
struct GreyView {
  const std::uint8_t* data = nullptr;
  int width = 0, height = 0;
  std::size_t stride = 0;
};

// What a panel shows, read back from the display controller: grey levels,
// row-major, the mode's size; empty when the panel is dark (nothing
// scanned out, or all black).
struct PanelImage {
  int width = 0, height = 0;
  std::vector<std::uint8_t> grey;
  bool dark() const { return grey.empty(); }
};

struct Flip {
  std::uint64_t sequence = 0;           // patterns shown since the display was opened (1, 2, ...)
  std::chrono::nanoseconds vblank{0};   // CLOCK_MONOTONIC of the vertical blank that showed it
};

class Display {
 public:
  virtual ~Display() = default;

  virtual std::vector<DisplayOutput> outputs() const = 0;
  // The mode patterns are shown in; show() needs images of exactly its size.
  virtual DisplayMode mode() const = 0;
  // Shows `pattern` full screen and returns once it is on the panel.
  // Errors: a pattern of another size (kInvalidArgument), no flip event
  // within `timeout` (kTimeout), the device refusing (kIo, kBusy).
  virtual Expected<Flip> show(const GreyView& pattern, std::chrono::milliseconds timeout) = 0;
  // All pixels black (the safe state: no light on the wafer between runs).
  virtual Status dark(std::chrono::milliseconds timeout) = 0;
  // Puts back what was on the screen when the display was opened. Also done
  // by the destructor; calling it twice is harmless.
  virtual Status restore() = 0;
  // What the panel shows now, read back from the buffer being scanned out
  // (a simulated camera looking at a real panel uses it: the rig's
  // end-to-end measurement, docs/hardware.md "A simulated camera on a real
  // panel"). A display that cannot says so (kInvalidArgument).
  virtual Expected<PanelImage> scanned_out() const {
    return Error{ErrorCode::kInvalidArgument, "display", "this display cannot be read back"};
  }
};

}  // namespace pmd::hal
