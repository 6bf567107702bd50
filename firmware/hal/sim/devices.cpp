// The sim display, camera, trigger and stage I/O: thin faces of one World.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <optional>
#include <system_error>
#include <thread>

#include <nlohmann/json.hpp>

#include "hal/config.hpp"
#include "hal/sim/backend.hpp"
#include "hal/sim/line_tap.hpp"
#include "hal/sim/sim_wafer.hpp"
#include "hal/sim/world.hpp"
#include "hal/thread_priority.hpp"
#include "json/json_fields.hpp"

namespace pmd::hal::sim {
namespace {

using Clock = std::chrono::steady_clock;

std::chrono::nanoseconds monotonic_now() { return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()); }

// The simulated tool's samples, placed in its world by their ids.
class WorldSimulation final : public Simulation {
 public:
  explicit WorldSimulation(std::shared_ptr<World> world) : world_(std::move(world)) {}

  Status place(const Sample& sample) override {
    std::optional<pmd::sim::Scene> scene;
    if (sample.sphere) {
      PMD_TRY_ASSIGN(scene, sim_sphere_scene(*sample.sphere, world_->scene()));
    } else if (const auto wafer = parse_sim_wafer_id(sample.wafer_id)) {
      PMD_TRY_ASSIGN(scene, sim_wafer_scene(*wafer, sample.stage, world_->scene(), sample.measurement_id));
    } else if (const auto mirror = parse_sim_mirror_id(sample.wafer_id)) {
      PMD_TRY_ASSIGN(scene, sim_mirror_scene(*mirror, world_->scene(), sample.measurement_id));
    } else if (const auto board = parse_sim_board_id(sample.wafer_id)) {
      // Rendered on a bulk thread, as tracing a wafer is: it stands for the
      // engineer placing the board, not for pmdd's work.
      PMD_TRY_ASSIGN(Image<std::uint16_t> img, run_as_bulk(kSimulatedHardwarePriority, [&] {
                       return sim_board_image(*board, world_->scene(), sample.measurement_id);
                     }));
      return world_->place_still(std::make_shared<const Image<std::uint16_t>>(std::move(img)));
    } else {
      return Status::Ok();
    }
    return world_->place_wafer(*scene);
  }
  std::optional<double> wafer_diameter_mm(const std::string& wafer_id) const override {
    const auto wafer = parse_sim_wafer_id(wafer_id);
    if (!wafer && (parse_sim_mirror_id(wafer_id) || parse_sim_board_id(wafer_id))) return 300.0;  // calibration targets: a 300 mm view
    return wafer ? std::optional<double>(wafer->diameter_mm) : std::nullopt;
  }
  CameraModel camera() const override { return world_->scene().camera; }
  ScreenModel screen() const override { return world_->scene().screen; }

 private:
  std::shared_ptr<World> world_;
};

Expected<std::shared_ptr<World>> world_of(OpenContext& ctx) {
  PMD_TRY_ASSIGN(auto world, ctx.shared<World>("sim", [&]() {
    return World::from_config(jf::optional_member(ctx.root(), "sim"), jf::join(ctx.root_path(), "sim"));
  }));
  if (!ctx.simulation()) ctx.set_simulation(std::make_shared<WorldSimulation>(world));
  return world;
}

// ---------------------------------------------------------------- display

class SimDisplay final : public Display {
 public:
  explicit SimDisplay(std::shared_ptr<World> world) : world_(std::move(world)), epoch_(Clock::now()) {
    const auto s = world_->scene().screen;
    mode_.width = s.width_px;
    mode_.height = s.height_px;
    mode_.refresh_hz = world_->options().vblank_hz;
    mode_.preferred = true;
    mode_.name = std::to_string(s.width_px) + "x" + std::to_string(s.height_px);
  }
  ~SimDisplay() override { world_->clear_panel(); }

  std::vector<DisplayOutput> outputs() const override { return {DisplayOutput{"SIM-1", true, {mode_}}}; }
  DisplayMode mode() const override { return mode_; }

  Expected<Flip> show(const GreyView& p, std::chrono::milliseconds timeout) override {
    if (p.width != mode_.width || p.height != mode_.height)
      return invalid("pattern", std::to_string(p.width) + " x " + std::to_string(p.height) + " does not fill the " + mode_.name + " panel");
    if (p.data == nullptr || p.stride < static_cast<std::size_t>(p.width)) return invalid("pattern", "no pixels or a stride shorter than a row");
    if (p.stride == static_cast<std::size_t>(p.width)) {
      PMD_TRY(world_->show({p.data, static_cast<std::size_t>(p.width) * static_cast<std::size_t>(p.height)}, p.width, p.height));
    } else {
      std::vector<std::uint8_t> packed(static_cast<std::size_t>(p.width) * static_cast<std::size_t>(p.height));
      for (int y = 0; y < p.height; ++y)
        std::copy_n(p.data + static_cast<std::size_t>(y) * p.stride, p.width, packed.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(p.width));
      PMD_TRY(world_->show(packed, p.width, p.height));
    }
    return next_vblank(timeout);
  }

  Status dark(std::chrono::milliseconds timeout) override {
    world_->clear_panel();
    auto f = next_vblank(timeout);
    return f.ok() ? Status::Ok() : Status(f.error());
  }

  Status restore() override {
    world_->clear_panel();  // nothing was on the simulated panel before
    return Status::Ok();
  }

 private:
  // A flip completes at the next vertical blank of a free-running panel.
  Expected<Flip> next_vblank(std::chrono::milliseconds timeout) {
    const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / mode_.refresh_hz));
    const auto now = Clock::now();
    const auto next = epoch_ + period * ((now - epoch_) / period + 1);
    if (next - now > timeout) return Error{ErrorCode::kTimeout, "display SIM-1", "no vblank within " + std::to_string(timeout.count()) + " ms"};
    std::this_thread::sleep_until(next);
    return Flip{++sequence_, std::chrono::duration_cast<std::chrono::nanoseconds>(next.time_since_epoch())};
  }

  std::shared_ptr<World> world_;
  Clock::time_point epoch_;
  DisplayMode mode_;
  std::uint64_t sequence_ = 0;
};

// ----------------------------------------------------------------- camera

// Buffers shared with the frames handed out, so that a frame that outlives
// the camera still returns its buffer safely.
struct Pool {
  std::mutex mu;
  std::vector<std::vector<std::byte>> buffers;
  std::vector<std::size_t> free;
};

// Where the simulated camera looks, when not at the simulated panel: a real
// display's scan-out, and a real GPIO line wired to its Line0
// (docs/hardware.md "A simulated camera on a real panel").
struct CameraView {
  const Display* panel = nullptr;   // null: the world's panel (the sim display)
  std::optional<int> line0_gpio;    // the kernel's GPIO number; unset: the world's trigger line
  std::string tracefs = "/sys/kernel/tracing";
};

class SimCamera final : public Camera {
 public:
  SimCamera(std::shared_ptr<World> world, CameraView view) : world_(std::move(world)), view_(std::move(view)) {
    const auto c = world_->scene().camera;
    info_.id = "sim";
    info_.vendor = "pmd";
    info_.model = "simulated camera";
    info_.serial = "SIM0001";
    info_.sensor = {c.width, c.height};
    info_.formats = {PixelFormat::kMono8, PixelFormat::kMono16};
    if (world_->bit_depth() <= 12) info_.formats.insert(info_.formats.begin() + 1, PixelFormat::kMono12);
    settings_.roi = Roi{0, 0, c.width, c.height};
  }
  ~SimCamera() override { (void)stop(); }

  const CameraInfo& info() const override { return info_; }

  Status configure(const CameraSettings& s) override {
    if (running_) return Error{ErrorCode::kBusy, "camera sim", "configure while streaming: stop first"};
    if (std::find(info_.formats.begin(), info_.formats.end(), s.pixel_format) == info_.formats.end())
      return invalid("camera sim: PixelFormat", std::string("the simulated camera does not offer ") + std::string(to_string(s.pixel_format)));
    Roi roi = s.roi.value_or(Roi{0, 0, info_.sensor.width, info_.sensor.height});
    if (roi.x < 0 || roi.y < 0 || roi.width < 1 || roi.height < 1 || roi.x + roi.width > info_.sensor.width ||
        roi.y + roi.height > info_.sensor.height)
      return invalid("camera sim: Width/Height/OffsetX/OffsetY", "ROI outside the " + std::to_string(info_.sensor.width) + " x " +
                                                                       std::to_string(info_.sensor.height) + " sensor");
    if (s.trigger.enabled && s.trigger.source != "Line0" && s.trigger.source != "Software")
      return invalid("camera sim: TriggerSource", "\"" + s.trigger.source + "\" is not one of Line0, Software");
    if (s.trigger.enabled && s.trigger.activation != "RisingEdge")
      return invalid("camera sim: TriggerActivation", "\"" + s.trigger.activation + "\" is not RisingEdge");
    if (s.buffers < 2 || s.buffers > kMaxCameraBuffers) return invalid("camera sim: buffers", "must be 2 .. " + std::to_string(kMaxCameraBuffers));
    settings_ = s;
    settings_.roi = roi;
    return Status::Ok();
  }

  Status start() override {
    if (running_) return Status::Ok();
    if (!world_->camera_plugged()) return lost();
    const Roi roi = *settings_.roi;
    const std::size_t bytes = row_bytes(settings_.pixel_format, roi.width) * static_cast<std::size_t>(roi.height);
    auto pool = catch_bad_alloc("camera sim buffers", [&]() -> Expected<std::shared_ptr<Pool>> {
      auto p = std::make_shared<Pool>();
      p->buffers.assign(static_cast<std::size_t>(settings_.buffers), std::vector<std::byte>(bytes));
      for (std::size_t i = 0; i < p->buffers.size(); ++i) p->free.push_back(i);
      return p;
    });
    if (!pool.ok()) return pool.error();
    pool_ = std::move(*pool);
    {
      std::lock_guard lock(mu_);
      stopping_ = false;
      pending_.clear();
      ready_.clear();
      failed_.reset();  // a new acquisition: what failed in the last is no frame of this one
      replay_start_ = starts_++;
      replay_first_ = frame_index_;
    }
    const bool line0 = settings_.trigger.enabled && settings_.trigger.source == "Line0";
    if (line0 && view_.line0_gpio) {
      // The exposure starts at the edge the kernel set: the panel is read
      // back then, before the sequencer can show the next pattern (it waits
      // for this frame first).
      auto tap = GpioLineTap::open(
          view_.tracefs, *view_.line0_gpio, [this] { request_look(); },
          [this](Error e) {
            std::lock_guard lock(mu_);
            failed_ = std::move(e);
            cv_.notify_all();
          });
      if (!tap.ok()) return tap.error();
      tap_ = std::move(*tap);
    } else if (line0) {
      world_->set_pulse_listener([this](Exposure e) {
        if (view_.panel != nullptr) request_look();
        else request(std::move(e));
      });
    }
    try {
      worker_ = std::thread([this] { run(); });
    } catch (const std::system_error&) {
      tap_.reset();
      world_->set_pulse_listener(nullptr);
      return error_of_current_exception("camera");  // a thread that cannot start is memory that ran out
    }
    running_ = true;
    return Status::Ok();
  }

  Status stop() override {
    if (!running_) return Status::Ok();
    tap_.reset();
    world_->set_pulse_listener(nullptr);
    {
      std::lock_guard lock(mu_);
      stopping_ = true;
    }
    cv_.notify_all();
    worker_.join();
    running_ = false;
    std::lock_guard lock(mu_);
    ready_.clear();  // hands the queued frames' buffers back
    pending_.clear();  // exposures not yet read out are lost, as on a camera whose acquisition stops
    // The buffers go with the acquisition, as an Aravis stream's do (8
    // frames of 1920 x 1200 are 37 MB that processing would hold); frames
    // still held keep the pool until they are let go.
    pool_.reset();
    return Status::Ok();
  }

  Expected<Frame> next_frame(std::chrono::milliseconds timeout) override {
    if (!world_->camera_plugged()) return lost();
    if (!running_) return Error{ErrorCode::kInvalidArgument, "camera sim", "not started"};
    std::unique_lock lock(mu_);
    // The world has no way to wake this wait when the cable is pulled, so
    // wait in slices and look.
    const auto deadline = Clock::now() + timeout;
    while (ready_.empty()) {
      if (!world_->camera_plugged()) return lost();
      if (failed_) {
        Error e = *failed_;
        failed_.reset();
        return e;
      }
      if (cv_.wait_until(lock, std::min(deadline, Clock::now() + std::chrono::milliseconds(20))) == std::cv_status::timeout &&
          Clock::now() >= deadline && ready_.empty())
        return Error{ErrorCode::kTimeout, "camera sim", "no frame within " + std::to_string(timeout.count()) + " ms"};
    }
    Frame f = std::move(ready_.front());
    ready_.pop_front();
    ++stats_.delivered;
    return f;
  }

  Status software_trigger() override {
    if (!world_->camera_plugged()) return lost();
    if (!running_) return Error{ErrorCode::kInvalidArgument, "camera sim: TriggerSoftware", "the camera is not started"};
    if (!settings_.trigger.enabled || settings_.trigger.source != "Software")
      return invalid("camera sim: TriggerSoftware", "TriggerSource is not Software (or the trigger is off)");
    request_look();
    return Status::Ok();
  }

  CameraStats stats() const override {
    std::lock_guard lock(mu_);
    return stats_;
  }

 private:
  static constexpr int kMaxPending = 64;

  Error lost() const { return Error{ErrorCode::kDeviceLost, "camera sim", "the camera is gone (unplugged)"}; }

  // The exposure of now: the panel read back from the real display first
  // when the camera looks at one. A panel that cannot be read makes no
  // exposure: the next frame is that error instead.
  std::optional<Exposure> look() {
    if (view_.panel != nullptr) {
      Expected<PanelImage> shown = view_.panel->scanned_out();
      Status s;
      if (!shown.ok()) s = shown.error();
      else if (shown->dark()) world_->clear_panel();
      else s = world_->show(shown->grey, shown->width, shown->height);
      if (!s.ok()) {
        std::lock_guard lock(mu_);
        failed_ = s.error();
        cv_.notify_all();
        return std::nullopt;
      }
    }
    return world_->expose();
  }

  void request_look() {
    if (std::optional<Exposure> e = look()) request(std::move(*e));
  }

  // One exposure taken at its trigger, read out (rendered) when the
  // camera's thread gets to it.
  void request(Exposure e) {
    {
      std::lock_guard lock(mu_);
      if (pending_.size() >= kMaxPending) {
        ++stats_.underruns;
        ++frame_index_;
        return;
      }
      pending_.push_back(std::move(e));
    }
    cv_.notify_all();
  }

  void run() {
    // The simulated camera stands for hardware that is not on this host:
    // its rendering yields to pmdd's own threads (the sequencer, the API),
    // as the processing worker does (docs/decisions.md "Thread priorities").
    make_bulk_thread(kSimulatedHardwarePriority);
    const bool free_run = !settings_.trigger.enabled;
    const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / world_->options().free_run_fps));
    auto next_tick = Clock::now() + period;
    for (;;) {
      std::uint64_t index = 0;
      Exposure exposure;
      {
        std::unique_lock lock(mu_);
        if (free_run) {
          cv_.wait_until(lock, next_tick, [&] { return stopping_; });
          if (stopping_) return;
          next_tick += period;
          exposure = world_->expose();
        } else {
          cv_.wait(lock, [&] { return stopping_ || !pending_.empty(); });
          if (stopping_) return;
          exposure = std::move(pending_.front());
          pending_.pop_front();
        }
        index = frame_index_++;
      }
      produce(exposure, index);
    }
  }

  void produce(const Exposure& exposure, std::uint64_t index) {
    std::size_t slot = 0;
    {
      std::lock_guard lock(pool_->mu);
      if (pool_->free.empty()) {
        std::lock_guard l2(mu_);
        ++stats_.underruns;
        return;
      }
      slot = pool_->free.back();
      pool_->free.pop_back();
    }
    auto give_back = [pool = pool_, slot] {
      std::lock_guard lock(pool->mu);
      pool->free.push_back(slot);
    };
    auto image = world_->replaying() ? world_->replayed(replay_start_, index - replay_first_) : World::render(exposure, index);
    if (!image.ok()) {
      give_back();
      std::lock_guard lock(mu_);
      ++stats_.incomplete;
      // Memory that ran out is said so at the next frame, not left to
      // look like a camera that stopped sending (a timeout, 202).
      if (is_out_of_memory(image.error())) failed_ = image.error();
      cv_.notify_all();
      return;
    }
    const Roi roi = *settings_.roi;
    FrameInfo fi;
    fi.frame_id = index;
    fi.width = roi.width;
    fi.height = roi.height;
    fi.format = settings_.pixel_format;
    fi.stride = row_bytes(fi.format, roi.width);
    std::vector<std::byte>& buf = pool_->buffers[slot];
    // Counts scaled to the format's depth, MSB-aligned as most cameras do:
    // a 12-bit sensor in Mono16 reads 0 .. 65520.
    // Replayed frames are kept frames: counts at the pixel format's depth
    // already, as the camera delivered them when they were recorded.
    const int target = bit_depth(fi.format), depth = world_->replaying() ? target : world_->bit_depth();
    for (int y = 0; y < roi.height; ++y) {
      const std::uint16_t* src = &(*image)(roi.x, roi.y + y);
      std::byte* dst = buf.data() + fi.stride * static_cast<std::size_t>(y);
      for (int x = 0; x < roi.width; ++x) {
        const auto v = static_cast<std::uint16_t>(target >= depth ? src[x] << (target - depth) : src[x] >> (depth - target));
        if (fi.format == PixelFormat::kMono8) {
          dst[x] = static_cast<std::byte>(v);
        } else {
          dst[2 * x] = static_cast<std::byte>(v & 0xff);
          dst[2 * x + 1] = static_cast<std::byte>(v >> 8);
        }
      }
    }
    fi.host_timestamp = monotonic_now();
    fi.device_timestamp_ns = static_cast<std::uint64_t>(fi.host_timestamp.count());
    Frame frame(fi, std::span<const std::byte>(buf.data(), buf.size()), give_back);
    {
      std::lock_guard lock(mu_);
      ready_.push_back(std::move(frame));
    }
    cv_.notify_all();
  }

  std::shared_ptr<World> world_;
  CameraView view_;
  std::unique_ptr<GpioLineTap> tap_;  // while started, with a Line0 GPIO
  CameraInfo info_;
  CameraSettings settings_;
  std::shared_ptr<Pool> pool_;
  std::thread worker_;
  std::atomic<bool> running_{false};
  mutable std::mutex mu_;
  std::condition_variable cv_;
  bool stopping_ = false;
  std::deque<Exposure> pending_;  // triggered, not yet read out
  std::uint64_t frame_index_ = 0;
  std::uint64_t starts_ = 0;                              // acquisitions started
  std::uint64_t replay_start_ = 0, replay_first_ = 0;   // this acquisition's number and first frame index
  std::deque<Frame> ready_;
  std::optional<Error> failed_;  // a frame that could not be rendered for want of memory
  CameraStats stats_;
};

// ---------------------------------------------------------------- trigger

class SimTrigger final : public Trigger {
 public:
  SimTrigger(std::shared_ptr<World> world, PulseSettings pulse) : world_(std::move(world)), pulse_(pulse) {}
  ~SimTrigger() override { (void)disarm(); }
  Status arm() override {
    armed_ = true;
    return Status::Ok();
  }
  Status fire() override {
    if (!armed_) return Error{ErrorCode::kInvalidArgument, "trigger sim", "fire before arm"};
    std::this_thread::sleep_for(pulse_.width);  // the pulse's rising edge starts the exposure; fire returns at its end
    world_->pulse();
    ++count_;
    return Status::Ok();
  }
  std::uint64_t count() const override { return count_; }
  Status disarm() override {
    armed_ = false;
    return Status::Ok();
  }

 private:
  std::shared_ptr<World> world_;
  PulseSettings pulse_;
  bool armed_ = false;
  std::atomic<std::uint64_t> count_{0};
};

// ------------------------------------------------------------------ stage

class SimStage final : public StageIo {
 public:
  explicit SimStage(std::shared_ptr<World> world) : world_(std::move(world)) {}
  ~SimStage() override { (void)safe_state(); }
  std::vector<std::string> output_names() const override { return {"vacuum", "lift_pins"}; }
  std::vector<std::string> input_names() const override { return {"wafer_present", "door_closed", "vacuum_ok"}; }
  Status set_output(std::string_view name, bool active) override { return world_->set_output(name, active); }
  Expected<bool> output(std::string_view name) override { return world_->output(name); }
  Expected<bool> input(std::string_view name) override { return world_->input(name); }
  Status wait_input(std::string_view name, bool level, std::chrono::milliseconds timeout) override {
    const auto deadline = Clock::now() + timeout;
    std::uint64_t seen = world_->io_generation();
    for (;;) {
      PMD_TRY_ASSIGN(const bool v, world_->input(name));
      if (v == level) return Status::Ok();
      if (Clock::now() >= deadline)
        return Error{ErrorCode::kTimeout, "stage sim: " + std::string(name),
                     std::string("did not become ") + (level ? "active" : "inactive") + " within " + std::to_string(timeout.count()) + " ms"};
      seen = world_->wait_io_change(seen, deadline);
    }
  }
  Status safe_state() override {
    PMD_TRY(world_->set_output("vacuum", false));
    return world_->set_output("lift_pins", false);
  }

 private:
  std::shared_ptr<World> world_;
};

// The camera section's "panel" ("sim", the default, or "display": the
// opened display's scan-out, which must be the simulated panel's size),
// "line0_gpio" and "tracefs".
Expected<CameraView> camera_view(const nlohmann::json& section, const std::string& path, const OpenContext& ctx, const World& world) {
  CameraView v;
  PMD_TRY_ASSIGN(const std::string panel, jf::string_or(section, "panel", path, "sim"));
  const std::string panel_field = jf::join(path, "panel");
  if (panel == "display") {
    if (ctx.display() == nullptr) return invalid(panel_field, "\"display\" needs a display section");
    if (auto probe = ctx.display()->scanned_out(); !probe.ok()) return invalid(panel_field, probe.error().message());
    const DisplayMode m = ctx.display()->mode();
    const auto screen = world.scene().screen;
    if (m.width != screen.width_px || m.height != screen.height_px)
      return invalid(panel_field, "the display's " + m.name + " mode is not the simulated panel's " + std::to_string(screen.width_px) + "x" +
                                      std::to_string(screen.height_px) + " (the screen of hardware.sim.scene)");
    v.panel = ctx.display();
  } else if (panel != "sim") {
    return invalid(panel_field, "\"" + panel + "\" is not one of sim, display");
  }
  if (jf::optional_member(section, "line0_gpio") != nullptr) {
    PMD_TRY_ASSIGN(const int gpio, jf::integer_or(section, "line0_gpio", path, 0));
    if (gpio < 0) return invalid(jf::join(path, "line0_gpio"), "must be a GPIO number >= 0 (the kernel's, as its gpio_value events give it)");
    v.line0_gpio = gpio;
  }
  PMD_TRY_ASSIGN(v.tracefs, jf::string_or(section, "tracefs", path, v.tracefs));
  return v;
}

}  // namespace

void add_backends(Backends& b) {
  b.displays["sim"] = [](const nlohmann::json& section, const std::string& path, OpenContext& ctx) -> Expected<std::unique_ptr<Display>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend"}));
    PMD_TRY_ASSIGN(auto world, world_of(ctx));
    return std::unique_ptr<Display>(std::make_unique<SimDisplay>(std::move(world)));
  };
  b.cameras["sim"] = [](const nlohmann::json& section, const std::string& path, OpenContext& ctx) -> Expected<std::unique_ptr<Camera>> {
    PMD_TRY(jf::check_known_fields(section, path,
                                   {"backend", "pixel_format", "exposure_us", "gain_db", "roi", "buffers", "trigger", "panel", "line0_gpio", "tracefs"}));
    PMD_TRY_ASSIGN(const CameraSettings settings, parse_camera_settings(section, path));
    PMD_TRY_ASSIGN(auto world, world_of(ctx));
    PMD_TRY_ASSIGN(const CameraView view, camera_view(section, path, ctx, *world));
    auto cam = std::make_unique<SimCamera>(std::move(world), view);
    PMD_TRY(cam->configure(settings));
    return std::unique_ptr<Camera>(std::move(cam));
  };
  b.triggers["sim"] = [](const nlohmann::json& section, const std::string& path, OpenContext& ctx) -> Expected<std::unique_ptr<Trigger>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend", "width_us", "active_low"}));
    PMD_TRY_ASSIGN(const PulseSettings pulse, parse_pulse_settings(section, path));
    PMD_TRY_ASSIGN(auto world, world_of(ctx));
    return std::unique_ptr<Trigger>(std::make_unique<SimTrigger>(std::move(world), pulse));
  };
  b.stages["sim"] = [](const nlohmann::json& section, const std::string& path, OpenContext& ctx) -> Expected<std::unique_ptr<StageIo>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend"}));
    PMD_TRY_ASSIGN(auto world, world_of(ctx));
    return std::unique_ptr<StageIo>(std::make_unique<SimStage>(std::move(world)));
  };
}

}  // namespace pmd::hal::sim

namespace pmd::hal::sim {

std::shared_ptr<World> world_of(const Devices& devices) {
  const auto it = devices.shared.find("sim");
  return it == devices.shared.end() ? nullptr : std::static_pointer_cast<World>(it->second);
}

}  // namespace pmd::hal::sim
