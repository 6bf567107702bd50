#include "hal/sim/world.hpp"

#include <algorithm>
#include <cstring>
#include <system_error>

#include <nlohmann/json.hpp>

#include "dataset/dataset.hpp"
#include "dataset/images.hpp"
#include "hal/config.hpp"
#include "json/json_fields.hpp"
#include "sim/scene.hpp"

namespace pmd::hal::sim {
namespace {

PanelContent analyse(std::span<const std::uint8_t> image, int width, int height) {
  const auto W = static_cast<std::size_t>(width), H = static_cast<std::size_t>(height);
  bool rows_equal = true, cols_equal = true;
  for (std::size_t y = 1; y < H && rows_equal; ++y) rows_equal = std::memcmp(image.data(), image.data() + y * W, W) == 0;
  for (std::size_t y = 0; y < H && cols_equal; ++y) {
    const std::uint8_t* row = image.data() + y * W;
    cols_equal = std::all_of(row, row + W, [&](std::uint8_t c) { return c == row[0]; });
  }
  PanelContent p;
  if (rows_equal) {
    p.profile_axis = Axis::kU;  // one code per column
    p.codes.assign(image.begin(), image.begin() + static_cast<std::ptrdiff_t>(W));
  } else if (cols_equal) {
    p.profile_axis = Axis::kV;  // one code per row
    p.codes.resize(H);
    for (std::size_t y = 0; y < H; ++y) p.codes[y] = image[y * W];
  } else {
    p.codes.assign(image.begin(), image.end());
  }
  return p;
}

// "replay": directories of kept frames, each holding at least frame_000.png.
Expected<std::vector<std::filesystem::path>> replay_directories(const nlohmann::json& sim, const std::string& path) {
  std::vector<std::filesystem::path> dirs;
  const nlohmann::json* r = jf::optional_member(sim, "replay");
  if (r == nullptr) return dirs;
  if (!r->is_array() || r->empty()) return invalid(path, "must be a non-empty list of directories of frames (frame_000.png, ...)");
  for (std::size_t i = 0; i < r->size(); ++i) {
    const std::string at = jf::index(path, i);
    if (!(*r)[i].is_string() || (*r)[i].get<std::string>().empty()) return invalid(at, "must be a directory's path");
    const std::filesystem::path dir = (*r)[i].get<std::string>();
    std::error_code ec;
    if (!std::filesystem::is_regular_file(dir / kept_frame_name(0), ec))
      return invalid(at, "\"" + dir.string() + "\" holds no " + kept_frame_name(0) + " (a measurement's frames/, kept with keep_raw_frames)");
    dirs.push_back(dir);
  }
  return dirs;
}

}  // namespace

Expected<std::shared_ptr<World>> World::create(const pmd::sim::Scene& scene, const WorldOptions& options) {
  std::shared_ptr<const pmd::sim::Renderer> renderer;
  if (options.replay.empty()) {
    PMD_TRY_ASSIGN(pmd::sim::Renderer r, pmd::sim::Renderer::create(scene, options.threads));
    renderer = std::make_shared<const pmd::sim::Renderer>(std::move(r));
  } else {
    PMD_TRY(pmd::sim::validate(scene));
  }
  std::shared_ptr<World> w(new World(std::make_shared<const pmd::sim::Scene>(scene), std::move(renderer), options));
  w->wafer_present_ = options.wafer_present;
  w->door_closed_ = options.door_closed;
  return w;
}

Expected<std::shared_ptr<World>> World::from_config(const nlohmann::json* sim, const std::string& path) {
  WorldOptions o;
  pmd::sim::Scene scene = pmd::sim::default_scene();
  if (sim != nullptr) {
    PMD_TRY(jf::check_known_fields(*sim, path, {"scene", "vblank_hz", "free_run_fps", "wafer_present", "door_closed", "threads", "replay"}));
    PMD_TRY_ASSIGN(o.replay, replay_directories(*sim, jf::join(path, "replay")));
    if (jf::optional_member(*sim, "scene") != nullptr) {
      PMD_TRY_ASSIGN(const std::string file, jf::string(*sim, "scene", path));
      PMD_TRY_ASSIGN(scene, pmd::sim::scene_from_file(file));
    }
    PMD_TRY_ASSIGN(o.vblank_hz, jf::number_or(*sim, "vblank_hz", path, o.vblank_hz));
    if (!(o.vblank_hz >= 1 && o.vblank_hz <= 1000)) return invalid(jf::join(path, "vblank_hz"), "must be 1 .. 1000 Hz");
    PMD_TRY_ASSIGN(o.free_run_fps, jf::number_or(*sim, "free_run_fps", path, o.free_run_fps));
    if (!(o.free_run_fps > 0 && o.free_run_fps <= 1000)) return invalid(jf::join(path, "free_run_fps"), "must be > 0 and <= 1000");
    PMD_TRY_ASSIGN(o.wafer_present, jf::boolean_or(*sim, "wafer_present", path, o.wafer_present));
    PMD_TRY_ASSIGN(o.door_closed, jf::boolean_or(*sim, "door_closed", path, o.door_closed));
    PMD_TRY_ASSIGN(o.threads, jf::integer_or(*sim, "threads", path, o.threads));
    if (o.threads < 1 || o.threads > 256) return invalid(jf::join(path, "threads"), "must be 1 .. 256");
  }
  auto w = create(scene, o);
  if (!w.ok()) {
    Error e = w.error();
    e.field = jf::join(jf::join(path, "scene"), e.field);
    return e;
  }
  return w;
}

Status World::show(std::span<const std::uint8_t> image, int width, int height) {
  auto content = catch_bad_alloc("sim panel", [&]() -> Expected<std::shared_ptr<const PanelContent>> {
    return std::make_shared<const PanelContent>(analyse(image, width, height));
  });
  if (!content.ok()) return content.error();
  std::lock_guard lock(mu_);
  panel_ = std::move(*content);
  return Status::Ok();
}

pmd::sim::Scene World::scene() const {
  std::lock_guard lock(mu_);
  return *scene_;
}

int World::bit_depth() const {
  std::lock_guard lock(mu_);
  return scene_->render.bit_depth;
}

Expected<Image<std::uint16_t>> World::replayed(std::uint64_t start, std::uint64_t k) const {
  if (options_.replay.empty()) return Error{ErrorCode::kInvalidArgument, "camera sim", "not replaying frames"};
  const auto& dir = options_.replay[static_cast<std::size_t>(start % options_.replay.size())];
  const int width = scene_->camera.width, height = scene_->camera.height;
  return read_frame_png(dir / kept_frame_name(static_cast<std::size_t>(k)), ImageSize{width, height}, "the simulated camera's sensor");
}

Status World::place_wafer(const pmd::sim::Scene& scene) {
  {
    std::lock_guard lock(mu_);
    const auto& now = *scene_;
    if (scene.screen.width_px != now.screen.width_px || scene.screen.height_px != now.screen.height_px ||
        scene.camera.width != now.camera.width || scene.camera.height != now.camera.height)
      return invalid("scene", "is another rig (camera or panel size differs from the simulated tool's)");
  }
  // Tracing the scene stands for the robot and the optics, not for pmdd's
  // work: it runs on bulk threads, as the simulated camera renders
  // (docs/decisions.md "Thread priorities"), or it would hold both cores
  // against the API for the second it takes.
  std::shared_ptr<const pmd::sim::Renderer> next;
  if (options_.replay.empty()) {
    PMD_TRY_ASSIGN(pmd::sim::Renderer r, run_as_bulk(kSimulatedHardwarePriority, [&] { return pmd::sim::Renderer::create(scene, options_.threads); }));
    next = std::make_shared<const pmd::sim::Renderer>(std::move(r));
  } else {
    PMD_TRY(pmd::sim::validate(scene));
  }
  auto placed = std::make_shared<const pmd::sim::Scene>(scene);
  std::lock_guard lock(mu_);
  scene_ = std::move(placed);
  renderer_ = std::move(next);
  still_.reset();
  return Status::Ok();
}

Status World::place_still(std::shared_ptr<const Image<std::uint16_t>> image) {
  std::lock_guard lock(mu_);
  if (!image || image->width != scene_->camera.width || image->height != scene_->camera.height)
    return invalid("still", "must be an image of the camera's size");
  still_ = std::move(image);
  return Status::Ok();
}

Exposure World::expose() const {
  std::lock_guard lock(mu_);
  return Exposure{panel_, renderer_, still_};
}

Expected<Image<std::uint16_t>> World::render(const Exposure& exposure, std::uint64_t frame_index) {
  if (exposure.still) return catch_bad_alloc("sim camera", [&]() -> Expected<Image<std::uint16_t>> { return *exposure.still; });
  if (!exposure.renderer) return Error{ErrorCode::kInvalidArgument, "camera sim", "nothing to render: the world replays frames"};
  const pmd::sim::Renderer& renderer = *exposure.renderer;
  const PanelContent* panel = exposure.panel.get();
  return catch_bad_alloc("sim camera", [&]() -> Expected<Image<std::uint16_t>> {
    if (panel == nullptr) {
      // Panel off: what the camera sees with no light from the panel.
      const auto& s = renderer.scene().screen;
      const std::vector<std::uint8_t> black(static_cast<std::size_t>(s.width_px), 0);
      return renderer.render_profile(Axis::kU, black, frame_index);
    }
    if (panel->profile_axis) return renderer.render_profile(*panel->profile_axis, panel->codes, frame_index);
    return renderer.render_panel(panel->codes, frame_index);
  });
}

void World::pulse() {
  Listener l;
  Exposure e;
  {
    std::lock_guard lock(mu_);
    ++pulses_;
    l = listener_;
    e = Exposure{panel_, renderer_, still_};
  }
  if (l) l(std::move(e));
}

std::uint64_t World::pulses() const {
  std::lock_guard lock(mu_);
  return pulses_;
}

void World::set_pulse_listener(Listener listener) {
  std::lock_guard lock(mu_);
  listener_ = std::move(listener);
}

Expected<bool> World::input(std::string_view name) const {
  std::lock_guard lock(mu_);
  if (name == "wafer_present") return wafer_present_;
  if (name == "door_closed") return door_closed_;
  if (name == "vacuum_ok") return vacuum_ && wafer_present_ && !lift_pins_;
  return Error{ErrorCode::kNotFound, std::string(name), "no such input on the simulated stage (wafer_present, door_closed, vacuum_ok)"};
}

Status World::set_output(std::string_view name, bool on) {
  std::lock_guard lock(mu_);
  if (name == "vacuum") vacuum_ = on;
  else if (name == "lift_pins") lift_pins_ = on;
  else return Error{ErrorCode::kNotFound, std::string(name), "no such output on the simulated stage (vacuum, lift_pins)"};
  ++io_generation_;
  changed_.notify_all();
  return Status::Ok();
}

Expected<bool> World::output(std::string_view name) const {
  std::lock_guard lock(mu_);
  if (name == "vacuum") return vacuum_;
  if (name == "lift_pins") return lift_pins_;
  return Error{ErrorCode::kNotFound, std::string(name), "no such output on the simulated stage (vacuum, lift_pins)"};
}

void World::set_wafer_present(bool present) {
  std::lock_guard lock(mu_);
  wafer_present_ = present;
  ++io_generation_;
  changed_.notify_all();
}

void World::set_door_closed(bool closed) {
  std::lock_guard lock(mu_);
  door_closed_ = closed;
  ++io_generation_;
  changed_.notify_all();
}

void World::unplug_camera() {
  std::lock_guard lock(mu_);
  camera_plugged_ = false;
  ++io_generation_;
  changed_.notify_all();
}

bool World::camera_plugged() const {
  std::lock_guard lock(mu_);
  return camera_plugged_;
}

void World::clear_panel() {
  std::lock_guard lock(mu_);
  panel_.reset();
}

std::uint64_t World::io_generation() const {
  std::lock_guard lock(mu_);
  return io_generation_;
}

std::uint64_t World::wait_io_change(std::uint64_t seen, std::chrono::steady_clock::time_point deadline) const {
  std::unique_lock lock(mu_);
  changed_.wait_until(lock, deadline, [&] { return io_generation_ != seen; });
  return io_generation_;
}

}  // namespace pmd::hal::sim
