#include "hal/registry.hpp"

#include <nlohmann/json.hpp>

#include "hal/config.hpp"
#include "json/json_fields.hpp"

namespace pmd::hal {
namespace {

// The hardware config's sections: a device each, and the simulator's own.
Status check_sections(const nlohmann::json& config, const std::string& path) {
  if (!config.is_object()) return invalid(path, "must be an object");
  return jf::check_known_fields(config, path, {"display", "camera", "trigger", "stage", "sim"});
}

// A device section's backend name, known to `table`, or why not.
template <class Device>
Expected<std::string> backend_of(const nlohmann::json& section, const std::string& field, const std::map<std::string, Factory<Device>>& table) {
  if (!section.is_object()) return invalid(field, "must be an object with a \"backend\"");
  PMD_TRY_ASSIGN(std::string name, jf::string(section, "backend", field));
  if (table.count(name) == 0) {
    std::string known;
    for (const auto& [n, f] : table) known.append(known.empty() ? "" : ", ").append(n);
    return invalid(jf::join(field, "backend"), "unknown backend \"" + name + "\" (known: " + known + ")");
  }
  return name;
}

template <class Device>
Expected<std::unique_ptr<Device>> open_one(const nlohmann::json& config, const std::string& path, const char* key,
                                           const std::map<std::string, Factory<Device>>& table, OpenContext& ctx) {
  const nlohmann::json* section = jf::optional_member(config, key);
  if (section == nullptr) return std::unique_ptr<Device>();
  const std::string field = jf::join(path, key);
  PMD_TRY_ASSIGN(const std::string name, backend_of(*section, field, table));
  return table.at(name)(*section, field, ctx);
}

template <class Device>
Status check_one(const nlohmann::json& config, const std::string& path, const char* key, const std::map<std::string, Factory<Device>>& table) {
  const nlohmann::json* section = jf::optional_member(config, key);
  if (section == nullptr) return Status::Ok();
  auto name = backend_of(*section, jf::join(path, key), table);
  if (!name.ok()) return name.error();
  return Status::Ok();
}

}  // namespace

const char* to_string(DeviceKind kind) {
  switch (kind) {
    case DeviceKind::kDisplay: return "display";
    case DeviceKind::kCamera: return "camera";
    case DeviceKind::kTrigger: return "trigger";
    case DeviceKind::kStage: return "stage";
  }
  return "device";
}

Devices::~Devices() {
  // Explicit order: the members' reverse declaration order is the same, but
  // saying it keeps a reordering of the fields from changing it.
  (void)safe_state();
  stage.reset();
  trigger.reset();
  camera.reset();
  if (display) (void)display->restore();
  display.reset();
  simulation.reset();
  shared.clear();
}

Status Devices::safe_state() {
  Status first;
  auto keep = [&first](Status s) {
    if (first.ok() && !s.ok()) first = std::move(s);
  };
  if (stage) keep(stage->safe_state());
  if (trigger) keep(trigger->disarm());
  if (camera) keep(camera->stop());
  if (display) keep(display->dark(std::chrono::milliseconds(1000)));
  return first;
}

Expected<Devices> open_devices(const nlohmann::json& config, const std::string& path, const Backends& backends) {
  PMD_TRY(check_sections(config, path));
  OpenContext ctx(config, path);
  Devices d;
  PMD_TRY_ASSIGN(d.display, open_one(config, path, "display", backends.displays, ctx));
  ctx.set_display(d.display.get());
  PMD_TRY_ASSIGN(d.camera, open_one(config, path, "camera", backends.cameras, ctx));
  ctx.set_camera(d.camera.get());
  PMD_TRY_ASSIGN(d.trigger, open_one(config, path, "trigger", backends.triggers, ctx));
  PMD_TRY_ASSIGN(d.stage, open_one(config, path, "stage", backends.stages, ctx));
  d.simulation = ctx.simulation();
  d.shared = ctx.take_shared();
  return d;
}

Status check_hardware_config(const nlohmann::json& config, const std::string& path, const Backends& backends) {
  PMD_TRY(check_sections(config, path));
  PMD_TRY(check_one(config, path, "display", backends.displays));
  PMD_TRY(check_one(config, path, "camera", backends.cameras));
  PMD_TRY(check_one(config, path, "trigger", backends.triggers));
  PMD_TRY(check_one(config, path, "stage", backends.stages));
  if (const nlohmann::json* camera = jf::optional_member(config, "camera")) PMD_TRY(parse_camera_settings(*camera, jf::join(path, "camera")));
  return Status::Ok();
}

}  // namespace pmd::hal
