// The PLC handshake's latency (docs/performance.md "PLC"): from the PLC's
// write of START to its first read of BUSY, by a libmodbus client polling
// the discrete inputs as fast as it can, against the baseline of one
// register read round trip on the same connection. Each START is followed
// by ABORT and RESET_ERROR, so one iteration costs a second, not a whole
// measurement.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <thread>
#include <vector>

#include <modbus.h>

#include "controller/controller.hpp"
#include "controller/plc_server.hpp"

#include "bench_main.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace pmd::controller;
namespace plc = pmd::plc;

struct Rig {
  fs::path dir = fs::temp_directory_path() / ("pmd_bench_plc_" + std::to_string(::getpid()));
  std::unique_ptr<Controller> controller;
  std::unique_ptr<PlcServer> plc;
  modbus_t* c = nullptr;
  Rig() {
    ControllerConfig cfg;
    cfg.state_dir = dir;
    cfg.hardware = default_sim_hardware();
    controller = std::move(Controller::create(cfg).value());
    PlcConfig p;
    p.port = 0;
    plc = std::move(PlcServer::start(*controller, p).value());
    c = modbus_new_tcp("127.0.0.1", plc->port());
    modbus_connect(c);
    modbus_set_slave(c, 1);
  }
  ~Rig() {
    modbus_close(c);
    modbus_free(c);
    plc.reset();
    controller.reset();
    fs::remove_all(dir);
  }
  bool wait_bit(int bit, bool level, std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    std::uint8_t di[6] = {};
    while (std::chrono::steady_clock::now() < until) {
      if (modbus_read_input_bits(c, 0, 6, di) == 6 && (di[bit] != 0) == level) return true;
    }
    return false;
  }
};

Rig& rig() {
  static Rig r;
  return r;
}

void BM_RegisterReadRoundTrip(benchmark::State& state) {
  Rig& r = rig();
  std::uint16_t ir[2];
  for (auto _ : state)
    if (modbus_read_input_registers(r.c, 0, 2, ir) != 2) return state.SkipWithError("read failed");
}
BENCHMARK(BM_RegisterReadRoundTrip)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_StartToBusy(benchmark::State& state) {
  Rig& r = rig();
  std::uint16_t hr[27] = {};
  hr[0] = 1;
  const char id[] = "sim-300-80";
  for (int k = 0; k < 10; k += 2) hr[2 + k / 2] = static_cast<std::uint16_t>((id[k] << 8) | id[k + 1]);
  if (modbus_write_registers(r.c, 0, 27, hr) != 27) return state.SkipWithError("write failed");
  std::vector<double> ms;
  for (auto _ : state) {
    if (!r.wait_bit(plc::kDiReady, true, 10s)) return state.SkipWithError("not READY");
    const auto t0 = std::chrono::steady_clock::now();
    modbus_write_bit(r.c, plc::kCoilStart, 1);
    if (!r.wait_bit(plc::kDiBusy, true, 5s)) return state.SkipWithError("no BUSY");
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    state.PauseTiming();
    modbus_write_bit(r.c, plc::kCoilAbort, 1);
    r.wait_bit(plc::kDiError, true, 30s);
    modbus_write_bit(r.c, plc::kCoilAbort, 0);
    modbus_write_bit(r.c, plc::kCoilStart, 0);
    modbus_write_bit(r.c, plc::kCoilResetError, 1);
    r.wait_bit(plc::kDiReady, true, 10s);
    modbus_write_bit(r.c, plc::kCoilResetError, 0);
    std::this_thread::sleep_for(60ms);  // the reset's level seen by a scan before the next START
    state.ResumeTiming();
  }
  std::sort(ms.begin(), ms.end());
  state.counters["median_ms"] = ms[ms.size() / 2];
  state.counters["max_ms"] = ms.back();
}
BENCHMARK(BM_StartToBusy)->Iterations(20)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

PMD_BENCHMARK_MAIN()
