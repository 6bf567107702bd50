// The line that starts an exposure: one pulse per pattern. count() is what
// the backend really fired, so the sequencer can check that frame k of a
// run belongs to trigger k.
#pragma once

#include <chrono>
#include <cstdint>

#include "base/status.hpp"

namespace pmd::hal {

struct PulseSettings {
  std::chrono::microseconds width{100};
  bool active_low = false;  // the line idles high and pulses low
};

class Trigger {
 public:
  virtual ~Trigger() = default;

  // Takes the line and drives it to idle. fire() before arm() is an error.
  virtual Status arm() = 0;
  // One pulse; returns once the pulse is over.
  virtual Status fire() = 0;
  // Pulses fired since the trigger was created.
  virtual std::uint64_t count() const = 0;
  // The line back to idle and released (the safe state); harmless twice.
  virtual Status disarm() = 0;
};

}  // namespace pmd::hal
