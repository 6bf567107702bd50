// pmdd-hw-check: bring up a real tool backend by backend (docs/hardware.md).
//
//   pmdd-hw-check --config hardware.json [--list] [--pattern SECONDS]
//                 [--fire N] [--grab FILE.png] [--inputs] [--set NAME=0|1]
//
// Opens the devices the config names, does what was asked in the order
// above, and leaves everything in its safe state. One line per step, and
// exit 0 when every step worked; the first failure is one line naming the
// device and the cause, exit 1 (2 for a bad command line or config).
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "base/version.hpp"
#include "dataset/images.hpp"
#include "hal/registry.hpp"
#include "json/json_fields.hpp"
#include "metrology/fringe/pattern.hpp"

namespace {

using namespace std::chrono_literals;
using pmd::Status;

int fail(const pmd::Error& e, int code = 1) {
  std::fprintf(stderr, "pmdd-hw-check: %s\n", e.message().c_str());
  return code;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"pmdd-hw-check: show a pattern, fire the trigger, grab a frame, read the stage inputs"};
  app.set_version_flag("--version", pmd::version_line("pmdd-hw-check"));
  std::string config_file;
  bool list = false, inputs = false;
  double pattern_s = 0;
  int fire = 0;
  std::string grab;
  std::vector<std::string> sets;
  app.add_option("--config", config_file, "hardware config (JSON; its \"hardware\" member or the whole file)")->required();
  app.add_flag("--list", list, "list display outputs and modes, and the camera");
  app.add_option("--pattern", pattern_s, "show a vertical fringe pattern for this many seconds");
  app.add_option("--fire", fire, "fire the trigger this many times (with the camera started, one frame each)");
  app.add_option("--grab", grab, "grab one frame after a trigger and write it as a 16-bit PNG");
  app.add_flag("--inputs", inputs, "read every stage input");
  app.add_option("--set", sets, "drive a stage output: NAME=1 or NAME=0 (the safe state is applied on exit)");
  CLI11_PARSE(app, argc, argv);

  auto doc = pmd::jf::read_json_file(config_file);
  if (!doc.ok()) return fail(doc.error(), 2);
  const nlohmann::json& hw = doc->contains("hardware") ? (*doc)["hardware"] : *doc;
  auto opened = pmd::hal::open_devices(hw);
  if (!opened.ok()) return fail(opened.error(), opened.error().code == pmd::ErrorCode::kInvalidArgument ? 2 : 1);
  pmd::hal::Devices& d = *opened;

  if (list) {
    if (d.display) {
      for (const auto& o : d.display->outputs()) {
        std::printf("display output %s%s:", o.name.c_str(), o.connected ? "" : " (disconnected)");
        for (const auto& m : o.modes) std::printf(" %s@%.0f%s", m.name.c_str(), m.refresh_hz, m.preferred ? "*" : "");
        std::printf("\n");
      }
      std::printf("display mode in use: %s\n", d.display->mode().name.c_str());
    }
    if (d.camera) {
      const auto& i = d.camera->info();
      std::printf("camera %s: %s %s serial %s, sensor %d x %d, formats", i.id.c_str(), i.vendor.c_str(), i.model.c_str(), i.serial.c_str(),
                  i.sensor.width, i.sensor.height);
      for (auto f : i.formats) std::printf(" %s", std::string(to_string(f)).c_str());
      std::printf("\n");
    }
  }
  if (pattern_s > 0) {
    if (!d.display) return fail(pmd::invalid("--pattern", "the config has no display"), 2);
    const auto m = d.display->mode();
    pmd::FringeFrame f;
    f.axis = pmd::Axis::kU;
    f.period_px = 64;
    const auto img = pmd::pattern_image(f, m.width, m.height, 2.2);
    auto flip = d.display->show({img.data(), m.width, m.height, static_cast<std::size_t>(m.width)}, 1000ms);
    if (!flip.ok()) return fail(flip.error());
    std::printf("pattern on %s at vblank %.6f s (monotonic)\n", m.name.c_str(), static_cast<double>(flip->vblank.count()) * 1e-9);
    std::this_thread::sleep_for(std::chrono::duration<double>(pattern_s));
  }
  if (fire > 0 || !grab.empty()) {
    if (!d.trigger || !d.camera) return fail(pmd::invalid("--fire/--grab", "the config needs a camera and a trigger"), 2);
    if (Status s = d.trigger->arm(); !s.ok()) return fail(s.error());
    if (Status s = d.camera->start(); !s.ok()) return fail(s.error());
    const int n = std::max(fire, 1);
    for (int k = 0; k < n; ++k) {
      const auto t0 = std::chrono::steady_clock::now();
      if (Status s = d.trigger->fire(); !s.ok()) return fail(s.error());
      auto f = d.camera->next_frame(5000ms);
      if (!f.ok()) return fail(f.error());
      const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      auto counts = pmd::hal::to_counts(*f);
      if (!counts.ok()) return fail(counts.error());
      std::uint16_t lo = 0xffff, hi = 0;
      double sum = 0;
      for (auto v : counts->data) {
        lo = std::min(lo, v);
        hi = std::max(hi, v);
        sum += v;
      }
      std::printf("trigger %llu -> frame %llu (%d x %d %s) in %.1f ms: counts %u .. %u, mean %.1f\n",
                  static_cast<unsigned long long>(d.trigger->count()), static_cast<unsigned long long>(f->info().frame_id), f->info().width,
                  f->info().height, std::string(to_string(f->info().format)).c_str(), ms, lo, hi, sum / static_cast<double>(counts->size()));
      if (!grab.empty() && k == n - 1) {
        if (Status s = pmd::write_frame_png(grab, *counts, std::max(8, pmd::hal::bit_depth(f->info().format))); !s.ok()) return fail(s.error());
        std::printf("frame written to %s\n", grab.c_str());
      }
    }
  }
  if (inputs) {
    if (!d.stage) return fail(pmd::invalid("--inputs", "the config has no stage"), 2);
    for (const auto& name : d.stage->input_names()) {
      auto v = d.stage->input(name);
      if (!v.ok()) return fail(v.error());
      std::printf("input %s: %s\n", name.c_str(), *v ? "active" : "inactive");
    }
  }
  for (const auto& s : sets) {
    if (!d.stage) return fail(pmd::invalid("--set", "the config has no stage"), 2);
    const auto eq = s.find('=');
    if (eq == std::string::npos || (s.substr(eq + 1) != "0" && s.substr(eq + 1) != "1"))
      return fail(pmd::invalid("--set", "\"" + s + "\" is not NAME=0 or NAME=1"), 2);
    if (Status st = d.stage->set_output(s.substr(0, eq), s.substr(eq + 1) == "1"); !st.ok()) return fail(st.error());
    std::printf("output %s driven %s\n", s.substr(0, eq).c_str(), s.substr(eq + 1) == "1" ? "active" : "inactive");
  }
  if (Status s = d.safe_state(); !s.ok()) return fail(s.error());
  std::printf("safe state applied\n");
  return 0;
}
