// The simulated tool's backends, registered as "sim" for every kind.
#pragma once

#include "hal/registry.hpp"

namespace pmd::hal::sim {

void add_backends(Backends& backends);

}  // namespace pmd::hal::sim

namespace pmd::hal::sim {

class World;
// The world the sim devices of `devices` share (null when none is sim):
// what a test or the demo uses to place a wafer or open the door.
std::shared_ptr<World> world_of(const Devices& devices);

}  // namespace pmd::hal::sim
