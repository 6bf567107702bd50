// The controller under CPU load. A binary of its own,
// run serially (RUN_SERIAL): its busy processes would starve the simulated
// cameras of every test that runs beside it.
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <set>
#include <stdexcept>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "controller/controller.hpp"
#include "json/json_fields.hpp"
#include "must.hpp"

namespace pmd::controller {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;
namespace fs = std::filesystem;

// CPU-bound processes at normal priority beside the daemon, for `seconds`
// (they end themselves, so a failed test leaves none behind).
std::vector<pid_t> start_burners(int n, int seconds) {
  std::vector<pid_t> pids;
  for (int k = 0; k < n; ++k) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
      volatile std::uint64_t x = 0;
      while (std::chrono::steady_clock::now() < end)
        for (int i = 0; i < 100000; ++i) x = x + 1;
      ::_exit(0);
    }
    if (pid > 0) pids.push_back(pid);
  }
  return pids;
}

void stop_burners(const std::vector<pid_t>& pids) {
  for (pid_t p : pids) {
    ::kill(p, SIGKILL);
    ::waitpid(p, nullptr, 0);
  }
}

// With a compile running beside it, a pre of a patterned wafer
// decoded 6 % of its pixels, ended done, and its post reported -415 MPa
// for a -150 MPa film. Under load a measurement may take longer or fail
// with a fault that names the cause; it never comes out done and other.
TEST(ControllerUnderLoad, AMeasurementBesideBusyProcessesIsTheIdleOneOrFailsWithItsFault) {
  const fs::path dir = fs::temp_directory_path() / ("pmd_controller_load_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  ControllerConfig c;
  c.state_dir = dir;
  c.hardware = default_sim_hardware();
  c.hardware["sim"]["vblank_hz"] = 240;
  c.frame_timeout = 1500ms;  // a starved camera times out soon, and is restarted
  c.frame_retries = 1;
  auto controller = must(Controller::create(c), "create");
  auto measure = [&](MeasurementKind kind) {
    StartRequest r;
    r.wafer_id = "sim-200--150-patterned";
    r.kind = kind;
    const StartOutcome s = controller->start(r);
    if (!s.ok()) throw std::runtime_error("start: " + s.error->message());
    return must(controller->wait(s.id, 600000ms), "wait");
  };
  const MeasurementRecord idle = measure(MeasurementKind::kPre);
  ASSERT_EQ(idle.state, RecordState::kDone) << idle.error_message;
  const json idle_summary = must(jf::read_json_file(controller->store().result_dir(idle.id) / "summary.json"), "summary");
  const double idle_valid = idle_summary["quality"]["figures"]["valid_fraction"].get<double>();

  const auto burners = start_burners(3, 30);
  const MeasurementRecord loaded = measure(MeasurementKind::kPre);
  stop_burners(burners);
  ::testing::Test::RecordProperty("loaded_state", std::string(to_string(loaded.state)) + " " + std::to_string(loaded.error_code));
  if (loaded.state == RecordState::kDone) {
    const json s = must(jf::read_json_file(controller->store().result_dir(loaded.id) / "summary.json"), "summary");
    EXPECT_NEAR(s["quality"]["figures"]["valid_fraction"].get<double>(), idle_valid, 0.002);
    ASSERT_TRUE(loaded.bow_um && idle.bow_um);
    EXPECT_NEAR(*loaded.bow_um, *idle.bow_um, 0.5);
  } else {
    EXPECT_EQ(loaded.state, RecordState::kFailed);
    const std::set<int> causes{code(Fault::kFrameTimeout), code(Fault::kFrameMismatch), code(Fault::kQualityGate)};
    EXPECT_TRUE(causes.count(loaded.error_code)) << loaded.error_code << ": " << loaded.error_message;
    EXPECT_FALSE(loaded.error_message.empty());
    must(controller->reset_error(), "reset");
  }
  // The post pairs with the latest pre that is done, and gives the film.
  const MeasurementRecord post = measure(MeasurementKind::kPost);
  ASSERT_EQ(post.state, RecordState::kDone) << post.error_message;
  ASSERT_TRUE(post.stress_mean_mpa);
  EXPECT_NEAR(*post.stress_mean_mpa, -150.0, 1.5);
  controller.reset();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace pmd::controller
