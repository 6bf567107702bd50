// The simulated tool: one world that the sim display, camera, trigger and
// stage I/O act on. The display puts a pattern on the simulated panel; a
// trigger pulse makes the camera render, through firmware/sim, what it sees
// of the scene on the stage while that pattern is up. A frame exists only
// when the trigger fires (or the camera runs free). Stage I/O follows the
// same physics as a real stage: vacuum holds only with a wafer on the
// chuck and the lift pins down.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "hal/thread_priority.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/fringe/pattern.hpp"
#include "sim/render.hpp"

namespace pmd::hal::sim {

// The simulated hardware's own work (the camera's rendering, the tracing of
// a placed wafer) stands for devices that use none of the controller's
// CPU: it runs in the idle class (docs/decisions.md "Thread priorities").
inline constexpr BulkPriority kSimulatedHardwarePriority{BulkScheduling::kIdle, 5};

struct WorldOptions {
  double vblank_hz = 60;        // the panel's refresh: a flip completes at the next vblank
  double free_run_fps = 10;     // frame rate with the camera's trigger off
  bool wafer_present = true;
  bool door_closed = true;
  int threads = 2;              // for tracing the scene once
  // Frames replayed instead of rendered: the k-th frame after the n-th
  // start of the camera's acquisition is frame_<k>.png (3 digits, as pmdd
  // keeps them) of directory n, the directories taken in turn. Nothing is
  // traced then: what remains is the product's own work and memory.
  std::vector<std::filesystem::path> replay;
};

// The panel's content, kept in the form the renderer draws fastest: a
// profile along one axis when the image is constant along the other (every
// fringe pattern), else the whole image.
struct PanelContent {
  std::optional<Axis> profile_axis;
  std::vector<std::uint8_t> codes;  // the profile, or the image row-major
};

// What one exposure sees: the panel and the wafer as they were at its
// trigger. A real camera exposes at the trigger's edge, however late it
// delivers the frame; the simulated one renders later, on a bulk thread
// that a busy machine may hold back for seconds, so it takes this snapshot
// at the pulse and renders from it (docs/decisions.md "Late frames").
struct Exposure {
  std::shared_ptr<const PanelContent> panel;  // null: panel dark
  std::shared_ptr<const pmd::sim::Renderer> renderer;
  // A diffuse target (a calibration board) before the camera instead of
  // the specular wafer: its image, whatever the panel shows.
  std::shared_ptr<const Image<std::uint16_t>> still;
};

class World {
 public:
  static Expected<std::shared_ptr<World>> create(const pmd::sim::Scene& scene, const WorldOptions& options);
  // From the config's "sim" section: {"scene": "file.json" (default: the
  // built-in 300 mm scene), "vblank_hz", "free_run_fps", "wafer_present",
  // "door_closed", "threads"}.
  static Expected<std::shared_ptr<World>> from_config(const nlohmann::json* sim, const std::string& path);

  // The scene on the stage now (a copy: place_wafer may replace it).
  pmd::sim::Scene scene() const;
  int bit_depth() const;  // the scene's camera counts
  // A robot places another wafer: the scene's wafer, surface, scattering,
  // rear reflection and render settings; the rig (camera and panel) must be
  // this world's. Traces the new scene before it takes effect.
  Status place_wafer(const pmd::sim::Scene& scene);
  // A diffuse target instead: every frame is `image` (the camera's size,
  // counts at bit_depth()) until place_wafer. Nothing is traced.
  Status place_still(std::shared_ptr<const Image<std::uint16_t>> image);
  const WorldOptions& options() const { return options_; }

  // Display side: the panel shows `image` (panel size, row-major) from now on.
  Status show(std::span<const std::uint8_t> image, int width, int height);
  // The panel and the wafer as they are now.
  Exposure expose() const;
  // What the camera records of an exposure; frame_index seeds the noise.
  static Expected<Image<std::uint16_t>> render(const Exposure& exposure, std::uint64_t frame_index);
  // What the camera records with the panel as it is now.
  Expected<Image<std::uint16_t>> render(std::uint64_t frame_index) const { return render(expose(), frame_index); }
  // Replaying (options().replay not empty): the k-th frame after the
  // acquisition's n-th start (0-based), read from its file.
  bool replaying() const { return !options_.replay.empty(); }
  Expected<Image<std::uint16_t>> replayed(std::uint64_t start, std::uint64_t k) const;

  // The trigger line: each pulse reaches whoever listens (the camera),
  // with the exposure it starts.
  void pulse();
  std::uint64_t pulses() const;
  using Listener = std::function<void(Exposure)>;
  void set_pulse_listener(Listener listener);

  // Stage I/O. Inputs: "wafer_present", "door_closed", "vacuum_ok";
  // outputs: "vacuum", "lift_pins".
  Expected<bool> input(std::string_view name) const;
  Status set_output(std::string_view name, bool on);
  Expected<bool> output(std::string_view name) const;
  // What an operator or a robot does: place or remove the wafer, open the door.
  void set_wafer_present(bool present);
  void set_door_closed(bool closed);
  // The camera's cable pulled: every camera call fails with kDeviceLost.
  void unplug_camera();
  bool camera_plugged() const;
  // The panel off (all black).
  void clear_panel();
  // Stage I/O changes are numbered; wait_io_change returns the number once
  // it differs from `seen`, or at `deadline` (the stage's edge waits).
  std::uint64_t io_generation() const;
  std::uint64_t wait_io_change(std::uint64_t seen, std::chrono::steady_clock::time_point deadline) const;

 private:
  World(std::shared_ptr<const pmd::sim::Scene> scene, std::shared_ptr<const pmd::sim::Renderer> renderer, const WorldOptions& options)
      : scene_(std::move(scene)), renderer_(std::move(renderer)), options_(options) {}

  std::shared_ptr<const pmd::sim::Scene> scene_;        // guarded by mu_
  std::shared_ptr<const pmd::sim::Renderer> renderer_;  // guarded by mu_; each render holds its own reference; null when replaying
  std::shared_ptr<const Image<std::uint16_t>> still_;   // guarded by mu_; a board before the camera (place_still)
  WorldOptions options_;
  mutable std::mutex mu_;
  mutable std::condition_variable changed_;
  std::shared_ptr<const PanelContent> panel_;  // null: panel dark
  std::uint64_t pulses_ = 0;
  Listener listener_;
  bool wafer_present_ = true, door_closed_ = true, vacuum_ = false, lift_pins_ = false, camera_plugged_ = true;
  std::uint64_t io_generation_ = 0;
};

}  // namespace pmd::hal::sim
