// "camera-software": a Trigger that fires the camera's TriggerSoftware
// command, for cameras without a trigger line and for tests. The camera
// must be configured with TriggerSource Software.
#pragma once

#include "hal/registry.hpp"

namespace pmd::hal::camera_software {

void add_backends(Backends& backends);

}  // namespace pmd::hal::camera_software
