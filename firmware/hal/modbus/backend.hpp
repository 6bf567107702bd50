// "modbus": stage I/O on a Modbus TCP remote-I/O module (libmodbus as the
// client). Outputs are coils, inputs are discrete inputs, both by address
// from the config; every request has a response timeout, and a module that
// stops answering is an error, never a hang.
#pragma once

#include "hal/registry.hpp"

namespace pmd::hal::modbus {

void add_backends(Backends& backends);

}  // namespace pmd::hal::modbus
