// The gpiod backend against the kernel's gpio-sim driver in the target rig:
// trigger pulses seen on the line, inputs driven by gpio-sim's pulls, an
// edge wait that times out, and the safe state when the process is killed.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <future>
#include <thread>

#include <nlohmann/json.hpp>

#include "hal/registry.hpp"
#include "must.hpp"
#include "rig_env.hpp"

namespace pmd::hal {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;
using test::rig_env;

std::string sim_line(int offset, const char* attr) {
  return rig_env("PMD_GPIOSIM_SYSFS") + "/sim_gpio" + std::to_string(offset) + "/" + attr;
}
int line_value(int offset) { return std::stoi(test::read_file_text(sim_line(offset, "value"))); }
void pull(int offset, bool up) { ASSERT_TRUE(test::write_file_text(sim_line(offset, "pull"), up ? "pull-up" : "pull-down")); }

json stage_config() {
  return json{{"stage",
               {{"backend", "gpiod"}, {"chip", rig_env("PMD_GPIOSIM_CHIP")},
                {"outputs", {{"vacuum", {{"line", "pmd2"}}}, {"lift_pins", {{"line", 3}, {"active_low", true}}}}},
                {"inputs", {{"wafer_present", {{"line", "pmd4"}, {"debounce_ms", 10}}}, {"door_closed", {{"line", "pmd5"}, {"active_low", true}}}}}}}};
}

// Every value the kernel sets on a gpio-sim line, from its gpio_value
// tracepoint (gpio-sim has no events for outputs, and sampling would miss
// 100 us pulses): the rig's recipe, tests/target/README.md.
class LineTrace {
 public:
  explicit LineTrace(int offset) : gpio_(std::stoi(rig_env("PMD_GPIOSIM_BASE")) + offset) {
    EXPECT_TRUE(test::write_file_text(kT + "/events/gpio/gpio_value/filter", "gpio == " + std::to_string(gpio_)));
    EXPECT_TRUE(test::write_file_text(kT + "/events/gpio/gpio_value/enable", "1"));
    EXPECT_TRUE(test::write_file_text(kT + "/trace", ""));
  }
  ~LineTrace() { (void)test::write_file_text(kT + "/events/gpio/gpio_value/enable", "0"); }
  // The values set, in order.
  std::vector<int> sets() const {
    std::ifstream f(kT + "/trace");
    std::vector<int> out;
    const std::string key = "gpio_value: " + std::to_string(gpio_) + " set ";
    for (std::string line; std::getline(f, line);) {
      const auto p = line.find(key);
      if (p != std::string::npos) out.push_back(line[p + key.size()] - '0');
    }
    return out;
  }

 private:
  inline static const std::string kT = "/sys/kernel/tracing";
  int gpio_;
};

TEST(TargetGpiod, TriggerPulsesAreCountedOnTheLine) {
  PMD_REQUIRE_TARGET_RIG();
  for (bool active_low : {false, true}) {
    SCOPED_TRACE(active_low ? "active low" : "active high");
    const int offset = active_low ? 1 : 0;
    Devices d = must(open_devices(json{{"trigger", {{"backend", "gpiod"}, {"chip", rig_env("PMD_GPIOSIM_CHIP")},
                                                    {"line", "pmd" + std::to_string(offset)}, {"width_us", 100},
                                                    {"active_low", active_low}}}}),
                     "open");
    const int idle = active_low ? 1 : 0;
    LineTrace trace(offset);
    must(d.trigger->arm(), "arm");
    EXPECT_EQ(line_value(offset), idle);
    const int n = 20;
    for (int k = 0; k < n; ++k) must(d.trigger->fire(), "fire");
    EXPECT_EQ(line_value(offset), idle);
    must(d.trigger->disarm(), "disarm");
    // Each pulse is one set to the active level and one back; arm and
    // disarm set the idle level.
    const std::vector<int> sets = trace.sets();
    int pulses = 0;
    for (std::size_t i = 0; i + 1 < sets.size(); ++i)
      if (sets[i] == 1 - idle && sets[i + 1] == idle) ++pulses;
    EXPECT_EQ(pulses, n);
    EXPECT_EQ(d.trigger->count(), static_cast<std::uint64_t>(n));
  }
}

TEST(TargetGpiod, InputsFollowThePullsAndEdgeWaitsTimeOut) {
  PMD_REQUIRE_TARGET_RIG();
  pull(4, false);
  pull(5, true);  // door_closed is active low: pulled up = open
  Devices d = must(open_devices(stage_config()), "open");
  StageIo& io = *d.stage;
  EXPECT_FALSE(must(io.input("wafer_present"), "wafer_present"));
  EXPECT_FALSE(must(io.input("door_closed"), "door_closed"));
  pull(4, true);
  EXPECT_TRUE(must(io.input("wafer_present"), "wafer_present"));
  const Status late = io.wait_input("door_closed", true, 100ms);
  ASSERT_FALSE(late.ok());
  EXPECT_EQ(late.error().code, ErrorCode::kTimeout);
  std::thread op([] {
    std::this_thread::sleep_for(50ms);
    pull(5, false);  // the door closes
  });
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(io.wait_input("door_closed", true, 5000ms).ok());
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2000ms);  // woken by the edge, not by the timeout
  op.join();
  // Outputs: logical levels, active-low applied by the kernel.
  EXPECT_EQ(line_value(2), 0);
  EXPECT_EQ(line_value(3), 1);  // lift_pins inactive, active low: high
  must(io.set_output("vacuum", true), "vacuum");
  must(io.set_output("lift_pins", true), "pins");
  EXPECT_EQ(line_value(2), 1);
  EXPECT_EQ(line_value(3), 0);
  must(io.safe_state(), "safe");
  EXPECT_EQ(line_value(2), 0);
  EXPECT_EQ(line_value(3), 1);
}

// A child holds the stage with the vacuum on; the parent kills it.
int run_holder(int ready_fd) {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  auto d = open_devices(stage_config());
  if (!d.ok() || !d->stage->set_output("vacuum", true).ok()) return 2;
  if (::write(ready_fd, "r", 1) != 1) return 3;
  int sig = 0;
  sigwait(&set, &sig);  // what pmdd does: SIGTERM is handled in order, not in a signal handler
  return d->safe_state().ok() ? 0 : 4;
}

TEST(TargetGpiod, SafeStateWhenTheProcessIsKilled) {
  PMD_REQUIRE_TARGET_RIG();
  pull(2, false);  // the wiring's pull on the vacuum valve line: off
  for (int sig : {SIGTERM, SIGKILL}) {
    SCOPED_TRACE(sig == SIGTERM ? "SIGTERM" : "SIGKILL");
    int p[2];
    ASSERT_EQ(::pipe(p), 0);
    const pid_t child = ::fork();
    if (child == 0) ::_exit(run_holder(p[1]));
    char c = 0;
    ASSERT_EQ(::read(p[0], &c, 1), 1);
    EXPECT_EQ(line_value(2), 1);  // vacuum on, held by the child
    ::kill(child, sig);
    int status = 0;
    ::waitpid(child, &status, 0);
    if (sig == SIGTERM) {
      EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    }
    // SIGTERM: the program applied the safe state. SIGKILL: the kernel
    // released the line and the pull holds it at the safe level.
    EXPECT_EQ(line_value(2), 0);
    ::close(p[0]);
    ::close(p[1]);
  }
}

TEST(TargetGpiod, BadInputNamesTheDeviceAndTheCause) {
  PMD_REQUIRE_TARGET_RIG();
  json c = stage_config();
  c["stage"]["chip"] = "/dev/gpiochip99";
  auto d = open_devices(c);
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().code, ErrorCode::kNotFound);
  EXPECT_EQ(d.error().field, "hardware.stage.chip");
  c = stage_config();
  c["stage"]["inputs"]["wafer_present"]["line"] = "no-such-line";
  d = open_devices(c);
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().field, "hardware.stage.inputs.wafer_present");
  // A line another consumer holds.
  Devices first = must(open_devices(stage_config()), "first");
  d = open_devices(stage_config());
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().code, ErrorCode::kBusy) << d.error().message();
}

}  // namespace
}  // namespace pmd::hal
