// Every backend of this build, by name. Adding a backend is one line here
// and one folder beside this file.
#include "hal/aravis/backend.hpp"
#include "hal/camera_software/backend.hpp"
#include "hal/drm/backend.hpp"
#include "hal/gpiod/backend.hpp"
#include "hal/modbus/backend.hpp"
#include "hal/registry.hpp"
#include "hal/sim/backend.hpp"

namespace pmd::hal {

const Backends& builtin_backends() {
  static const Backends backends = [] {
    Backends b;
    sim::add_backends(b);
    aravis::add_backends(b);
    camera_software::add_backends(b);
    modbus::add_backends(b);
    gpiod::add_backends(b);
    drm::add_backends(b);
    return b;
  }();
  return backends;
}

namespace {
template <class Map>
std::vector<std::string> names(const Map& m) {
  std::vector<std::string> out;
  for (const auto& [n, f] : m) out.push_back(n);
  return out;
}
}  // namespace

std::vector<std::string> backend_names(DeviceKind kind) {
  const Backends& b = builtin_backends();
  switch (kind) {
    case DeviceKind::kDisplay: return names(b.displays);
    case DeviceKind::kCamera: return names(b.cameras);
    case DeviceKind::kTrigger: return names(b.triggers);
    case DeviceKind::kStage: return names(b.stages);
  }
  return {};
}

}  // namespace pmd::hal
