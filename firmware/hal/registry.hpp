// Backends by name, and opening the tool's devices from the hardware
// config:
//
//   { "display": {"backend": "drm", ...}, "camera": {"backend": "aravis", ...},
//     "trigger": {"backend": "gpiod", ...}, "stage": {"backend": "modbus", ...},
//     "sim": {...} }
//
// Each section is optional. Backends register a factory per kind under a
// name (as libcamera's pipeline handlers do); the config picks one by its
// "backend" field, and an unknown name is refused with the known ones.
// Factories receive an OpenContext: the display and the camera already
// opened (for a simulated camera on a real panel, for the camera-software
// trigger) and state shared by the backends of one family
// (the simulated world that the sim display, camera, trigger and stage all
// act on).
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "hal/camera.hpp"
#include "hal/display.hpp"
#include "hal/sample.hpp"
#include "hal/stage_io.hpp"
#include "hal/trigger.hpp"
#include "base/status.hpp"

namespace pmd::hal {

enum class DeviceKind { kDisplay, kCamera, kTrigger, kStage };
const char* to_string(DeviceKind kind);

class OpenContext {
 public:
  OpenContext(const nlohmann::json& root, std::string root_path) : root_(root), root_path_(std::move(root_path)) {}
  const nlohmann::json& root() const { return root_; }  // the whole hardware config
  const std::string& root_path() const { return root_path_; }
  Camera* camera() const { return camera_; }  // null until the camera is open (it opens before the trigger)
  void set_camera(Camera* camera) { camera_ = camera; }
  Display* display() const { return display_; }  // null until the display is open (it opens first)
  void set_display(Display* display) { display_ = display; }
  // Set by the backends of a simulated tool (Devices::simulation).
  const std::shared_ptr<Simulation>& simulation() const { return simulation_; }
  void set_simulation(std::shared_ptr<Simulation> s) { simulation_ = std::move(s); }

  // State shared by one family of backends, made by `make` on first use.
  template <class T, class Make>
  Expected<std::shared_ptr<T>> shared(const std::string& family, Make&& make) {
    auto it = shared_.find(family);
    if (it == shared_.end()) {
      Expected<std::shared_ptr<T>> made = make();
      if (!made.ok()) return made.error();
      it = shared_.emplace(family, std::static_pointer_cast<void>(*made)).first;
    }
    return std::static_pointer_cast<T>(it->second);
  }
  std::map<std::string, std::shared_ptr<void>> take_shared() { return std::move(shared_); }

 private:
  const nlohmann::json& root_;
  std::string root_path_;
  Camera* camera_ = nullptr;
  Display* display_ = nullptr;
  std::shared_ptr<Simulation> simulation_;
  std::map<std::string, std::shared_ptr<void>> shared_;
};

template <class Device>
using Factory = std::function<Expected<std::unique_ptr<Device>>(const nlohmann::json& section, const std::string& path, OpenContext& ctx)>;

struct Backends {
  std::map<std::string, Factory<Display>> displays;
  std::map<std::string, Factory<Camera>> cameras;
  std::map<std::string, Factory<Trigger>> triggers;
  std::map<std::string, Factory<StageIo>> stages;
};

// Every backend this build has (hal/backends.cpp).
const Backends& builtin_backends();
std::vector<std::string> backend_names(DeviceKind kind);

// The opened devices. Destroyed stage first, display last, each applying
// its safe state; the shared state outlives them all.
struct Devices {
  std::map<std::string, std::shared_ptr<void>> shared;  // by family ("sim")
  // The simulated tool's samples and optics; null on a tool whose devices
  // are not simulated.
  std::shared_ptr<Simulation> simulation;
  std::unique_ptr<Display> display;
  std::unique_ptr<Camera> camera;
  std::unique_ptr<Trigger> trigger;
  std::unique_ptr<StageIo> stage;

  Devices() = default;
  Devices(Devices&&) = default;
  Devices& operator=(Devices&&) = default;
  ~Devices();

  // Screen dark, trigger idle, camera stopped, stage outputs safe: every
  // device is tried; the first error is returned.
  Status safe_state();
};

// Opens the sections of `config` that are present, display, camera, trigger,
// stage in that order. On an error the devices opened so far are put in
// their safe state and closed; the error names the section's field.
Expected<Devices> open_devices(const nlohmann::json& config, const std::string& path = "hardware",
                               const Backends& backends = builtin_backends());

// What open_devices refuses before it touches a device: unknown sections,
// a section that is not an object, an unknown backend, bad camera
// settings. The API's config check (Config.Set) uses it to refuse a file
// pmdd would not start with; a backend's own keys are checked when it opens.
Status check_hardware_config(const nlohmann::json& config, const std::string& path = "hardware",
                             const Backends& backends = builtin_backends());

}  // namespace pmd::hal
