// A wire from a real GPIO output to a simulated device's input: the
// rising edges that the kernel sets on one GPIO line, seen through its
// gpio_value tracepoint. An output line cannot be read back through the
// GPIO character device while pmdd drives it (the line is requested), and
// polling its value misses pulses of 100 us; the tracepoint records every
// set. The simulated camera on a real panel uses it as its Line0
// (docs/hardware.md "A simulated camera on a real panel").
//
// The tap works in a tracing instance of its own (tracefs's instances/),
// so that it neither consumes nor disturbs the system's own trace buffer
// (the rig's tests count the pulses there); it needs root, as tracefs does.
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "base/status.hpp"

namespace pmd::hal::sim {

class GpioLineTap {
 public:
  // Calls `on_rising` on the tap's thread for each low-to-high set of the
  // kernel's GPIO number `gpio`, and `on_error` once if reading the trace
  // fails. Errors: tracefs missing or not writable (kNotFound, kIo).
  static Expected<std::unique_ptr<GpioLineTap>> open(const std::string& tracefs, int gpio, std::function<void()> on_rising,
                                                     std::function<void(Error)> on_error);
  ~GpioLineTap();  // stops the thread, then removes the instance
  GpioLineTap(const GpioLineTap&) = delete;
  GpioLineTap& operator=(const GpioLineTap&) = delete;

 private:
  GpioLineTap() = default;
  void run();

  std::string instance_;
  std::string key_;  // "gpio_value: <gpio> set "
  int fd_ = -1;
  std::function<void()> on_rising_;
  std::function<void(Error)> on_error_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace pmd::hal::sim
