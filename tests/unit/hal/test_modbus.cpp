// The modbus stage I/O against a real Modbus TCP server (pymodbus, started
// here): outputs on coils, inputs on discrete inputs wired back to coils,
// a module that stops answering, one that refuses addresses, and one that
// is not there.
#include <gtest/gtest.h>

#include <csignal>
#include <thread>

#include <nlohmann/json.hpp>

#include "hal/registry.hpp"
#include "must.hpp"
#include "process.hpp"

namespace pmd::hal {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;

class ModbusStage : public ::testing::Test {
 protected:
  void SetUp() override {
    port_ = test::free_loopback_port();
    server_ = std::make_unique<test::ChildProcess>(
        std::vector<std::string>{PMD_SYSTEM_PYTHON, PMD_MODBUS_SERVER, std::to_string(port_)});
    ASSERT_TRUE(test::wait_for_tcp_port(port_, 20000ms)) << "pymodbus server did not start on port " << port_;
  }

  json config(int port) const {
    return json{{"stage",
                 {{"backend", "modbus"}, {"port", port}, {"timeout_ms", 200}, {"poll_ms", 5},
                  {"outputs", {{"vacuum", {{"line", 0}}}, {"lift_pins", {{"line", 1}, {"active_low", true}}},
                               {"drive_wafer", {{"line", 16}}}, {"drive_door", {{"line", 17}}}}},
                  {"inputs", {{"wafer_present", {{"line", 0}, {"debounce_ms", 20}}}, {"door_closed", {{"line", 1}}},
                              {"missing", {{"line", 100}}}}}}}};
  }

  int port_ = 0;
  std::unique_ptr<test::ChildProcess> server_;
};

TEST_F(ModbusStage, OutputsAndLoopedBackInputs) {
  Devices d = must(open_devices(config(port_)), "open");
  StageIo& io = *d.stage;
  // Opened in the safe state: all outputs inactive, so lift_pins (active
  // low) drives its coil high.
  EXPECT_FALSE(must(io.output("vacuum"), "vacuum"));
  EXPECT_FALSE(must(io.output("lift_pins"), "lift_pins"));
  must(io.set_output("vacuum", true), "vacuum on");
  EXPECT_TRUE(must(io.output("vacuum"), "vacuum"));
  EXPECT_FALSE(must(io.input("wafer_present"), "wafer_present"));
  must(io.set_output("drive_wafer", true), "drive");
  EXPECT_TRUE(must(io.input("wafer_present"), "wafer_present"));  // through the loopback, debounced
  // An edge wait that another party satisfies, and one that times out.
  std::thread later([&] {
    std::this_thread::sleep_for(50ms);
    (void)io.set_output("drive_door", true);
  });
  EXPECT_TRUE(io.wait_input("door_closed", true, 5000ms).ok());
  later.join();
  const Status late = io.wait_input("wafer_present", false, 100ms);
  ASSERT_FALSE(late.ok());
  EXPECT_EQ(late.error().code, ErrorCode::kTimeout);
  EXPECT_NE(late.error().field.find("wafer_present (discrete input 0)"), std::string::npos) << late.error().message();
  must(io.safe_state(), "safe");
  EXPECT_FALSE(must(io.output("vacuum"), "vacuum"));
}

TEST_F(ModbusStage, ExceptionAnswerIsAnErrorAndTheLinkStays) {
  Devices d = must(open_devices(config(port_)), "open");
  const auto bad = d.stage->input("missing");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, ErrorCode::kIo);
  EXPECT_NE(bad.error().reason.find("the module refused"), std::string::npos) << bad.error().message();
  EXPECT_TRUE(d.stage->output("vacuum").ok());  // still connected
}

TEST_F(ModbusStage, OutputTheModuleLacksIsRefusedAtOpen) {
  json c = config(port_);
  c["stage"]["outputs"]["beyond"] = {{"line", 200}};
  const auto d = open_devices(c);
  ASSERT_FALSE(d.ok());
  EXPECT_NE(d.error().field.find("beyond (coil 200)"), std::string::npos) << d.error().message();
  EXPECT_NE(d.error().reason.find("Illegal data address"), std::string::npos) << d.error().message();
}

TEST_F(ModbusStage, ModuleThatStopsAnsweringIsATimeoutThenRecovers) {
  Devices d = must(open_devices(config(port_)), "open");
  must(d.stage->set_output("vacuum", true), "vacuum on");
  server_->signal(SIGSTOP);  // the module hangs: the TCP link stays up, no answers
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = d.stage->output("vacuum");
  const auto took = std::chrono::steady_clock::now() - t0;
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kTimeout) << r.error().message();
  EXPECT_LT(took, 2000ms);  // the 200 ms response timeout, not a hang
  server_->signal(SIGCONT);
  // Reconnects after its backoff and reads the module's state again.
  bool ok = false;
  for (int i = 0; i < 100 && !ok; ++i) {
    std::this_thread::sleep_for(20ms);
    ok = d.stage->output("vacuum").ok();
  }
  EXPECT_TRUE(ok);
}

TEST_F(ModbusStage, ModuleThatIsNotThereIsRefusedAtOpen) {
  server_->stop();
  const auto d = open_devices(config(port_));
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().field, "stage modbus 127.0.0.1:" + std::to_string(port_));
  EXPECT_NE(d.error().reason.find("cannot connect"), std::string::npos) << d.error().message();
}

TEST(ModbusConfig, BadFieldsAreNamed) {
  auto err = [](json stage) {
    stage["backend"] = "modbus";
    const auto d = open_devices(json{{"stage", stage}});
    return d.ok() ? std::string() : d.error().field;
  };
  EXPECT_EQ(err(json{{"port", 70000}}), "hardware.stage.port");
  EXPECT_EQ(err(json{{"timeout_ms", "soon"}}), "hardware.stage.timeout_ms");
  EXPECT_EQ(err(json{{"outputs", {{"vacuum", {{"line", "COIL_A"}}}}}}), "hardware.stage.outputs.vacuum.line");
  EXPECT_EQ(err(json{{"inputs", {{"door", {{"line", 1}, {"debounce", 3}}}}}}), "hardware.stage.inputs.door.debounce");
  EXPECT_EQ(err(json{{"inputs", {{"door", {{"line", 1}, {"debounce_ms", -1}}}}}}), "hardware.stage.inputs.door.debounce_ms");
}

}  // namespace
}  // namespace pmd::hal
