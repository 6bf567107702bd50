// "gpiod": GPIO lines through libgpiod 1.6 (the v1 API; a 2.x backend would
// sit beside this one behind the same interfaces). A Trigger on one output
// line and StageIo on named lines, each line by chip and name or offset;
// active-low is the kernel's (the line request's flag), inputs are read
// with edge events, so waits sleep in the kernel instead of polling.
#pragma once

#include "hal/registry.hpp"

namespace pmd::hal::gpiod {

void add_backends(Backends& backends);

}  // namespace pmd::hal::gpiod
