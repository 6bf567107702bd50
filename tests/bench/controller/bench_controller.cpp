// The controller on the simulated tool (docs/performance.md "Controller"):
// wafers per hour with processing of wafer N overlapping the capture of
// wafer N+1 against the same wafers one after the other (the baseline,
// overlap off), measured in the same run; the capture's share of a wafer;
// and the process's peak resident memory.
#include <benchmark/benchmark.h>
#include <sys/resource.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <thread>
#include <vector>

#include "controller/controller.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace pmd::controller;

constexpr int kWafers = 3;

double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // kB on Linux
}

void BM_WafersInARow(benchmark::State& state) {
  const bool overlap = state.range(0) == 1;
  const fs::path dir = fs::temp_directory_path() / ("pmd_bench_ctl_" + std::to_string(::getpid()) + (overlap ? "_on" : "_off"));
  fs::remove_all(dir);
  ControllerConfig c;
  c.state_dir = dir;
  c.hardware = default_sim_hardware();
  c.overlap = overlap;
  auto ctl = Controller::create(c);
  if (!ctl.ok()) return state.SkipWithError(ctl.error().message().c_str());
  Controller& controller = **ctl;
  double capture_s = 0;
  for (auto _ : state) {
    auto sub = controller.subscribe(8192);
    std::vector<std::int64_t> ids;
    for (int k = 0; k < kWafers; ++k) {
      StartRequest r;
      r.wafer_id = "sim-300-200";
      // A start is refused (busy) while the previous wafer is still being
      // captured: the next one goes in as soon as the tool takes it.
      for (;;) {
        auto s = controller.start(r);
        if (s.ok()) {
          ids.push_back(s.id);
          break;
        }
        if (s.error->fault != Fault::kBusy) return state.SkipWithError(s.error->message().c_str());
        std::this_thread::sleep_for(20ms);
      }
    }
    for (auto id : ids) {
      auto m = controller.wait(id, 600s);
      if (!m.ok() || m->state != "done") return state.SkipWithError("a wafer failed");
    }
    std::map<std::int64_t, std::pair<std::chrono::system_clock::time_point, std::chrono::system_clock::time_point>> cap;
    while (auto e = sub->next(0ms)) {
      if (e->type != Event::Type::kProgress || e->step.rfind("capture ", 0) != 0) continue;
      auto& [first, last] = cap[e->measurement_id];
      if (e->step.rfind("capture 1/", 0) == 0) first = e->time;
      last = e->time;
    }
    for (const auto& [id, t] : cap) capture_s += std::chrono::duration<double>(t.second - t.first).count();
  }
  state.counters["wafers_per_hour"] =
      benchmark::Counter(static_cast<double>(kWafers) * static_cast<double>(state.iterations()) * 3600.0, benchmark::Counter::kIsRate);
  state.counters["capture_s_per_wafer"] = capture_s / (kWafers * static_cast<double>(state.iterations()));
  state.counters["peak_rss_mb"] = peak_rss_mb();
  state.SetLabel(overlap ? "overlap on" : "overlap off (baseline)");
  ctl->reset();
  fs::remove_all(dir);
}
BENCHMARK(BM_WafersInARow)->Arg(0)->Arg(1)->ArgName("overlap")->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
