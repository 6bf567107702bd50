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
// (they end themselves, so a failed test leaves none behind). In the
// test's own scheduling group, or each in a session of its own, which
// the kernel's autogroups make a group of its own.
enum class Group { kSame, kOther };
std::vector<pid_t> start_burners(int n, int seconds, Group group) {
  std::vector<pid_t> pids;
  for (int k = 0; k < n; ++k) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      if (group == Group::kOther) (void)::setsid();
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

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// With a compile running beside it, a pre of a patterned wafer
// decoded 6 % of its pixels, ended done, and its post reported -415 MPa
// for a -150 MPa film; with two busy processes a pre took 153 s instead of
// 4 s, its idle-class threads starved. Under load a measurement takes
// longer, in proportion to the load, and comes out as it does on an idle
// machine: busy processes in the daemon's own scheduling group (where the
// starvation guard moves its bulk threads to the normal class) and in
// another (where the kernel gives the daemon's group its share).
TEST(ControllerUnderLoad, AMeasurementBesideBusyProcessesTakesLongerInProportionAndComesOutTheSame) {
  const fs::path dir = fs::temp_directory_path() / ("pmd_controller_load_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  ControllerConfig c;
  c.state_dir = dir;
  c.hardware = default_sim_hardware();
  c.hardware["sim"]["vblank_hz"] = 240;
  auto controller = must(Controller::create(c), "create");
  auto measure = [&](MeasurementKind kind) {
    StartRequest r;
    r.wafer_id = "sim-200--150-patterned";
    r.kind = kind;
    const StartOutcome s = controller->start(r);
    if (!s.ok()) throw std::runtime_error("start: " + s.error->message());
    return must(controller->wait(s.id, 600000ms), "wait");
  };
  auto figures = [&](const MeasurementRecord& m) {
    return must(jf::read_json_file(controller->store().result_dir(m.id) / "summary.json"), "summary")["quality"]["figures"];
  };
  // Once unloaded first: the wafer's tracing, which the simulated world
  // makes once per wafer, is not what is timed.
  ASSERT_EQ(measure(MeasurementKind::kPre).state, RecordState::kDone);
  auto t0 = Clock::now();
  const MeasurementRecord idle = measure(MeasurementKind::kPre);
  const double idle_s = seconds_since(t0);
  ASSERT_EQ(idle.state, RecordState::kDone) << idle.error_message;
  const double idle_valid = figures(idle)["valid_fraction"].get<double>();

  for (const Group group : {Group::kSame, Group::kOther}) {
    const char* name = group == Group::kSame ? "same_group" : "other_group";
    SCOPED_TRACE(name);
    const auto burners = start_burners(3, 120, group);
    t0 = Clock::now();
    const MeasurementRecord loaded = measure(MeasurementKind::kPre);
    const double loaded_s = seconds_since(t0);
    stop_burners(burners);
    ::testing::Test::RecordProperty(std::string(name) + "_seconds", std::to_string(loaded_s));
    ASSERT_EQ(loaded.state, RecordState::kDone) << loaded.error_code << ": " << loaded.error_message;
    EXPECT_NEAR(figures(loaded)["valid_fraction"].get<double>(), idle_valid, 0.002);
    ASSERT_TRUE(loaded.bow_um && idle.bow_um);
    EXPECT_NEAR(*loaded.bow_um, *idle.bow_um, 0.5);
    // Three busy processes on this machine's cores at nice 0, the bulk
    // work at nice 5: its share is 335 / (3 x 1024 + 335) of the cores,
    // a tenth of what it has alone. Ten times, and the capture's own
    // pace, bound it; the starved run took 38 times.
    EXPECT_LT(loaded_s, 12.0 * idle_s + 5.0) << "idle " << idle_s << " s";
  }
  ::testing::Test::RecordProperty("idle_seconds", std::to_string(idle_s));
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
