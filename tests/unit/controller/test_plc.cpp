// pmdd's PLC server with real Modbus clients started by the test: mbpoll
// (Debian's Modbus master) for the test value in both word orders and the
// heartbeat, a pymodbus PLC for the handshake (pre, then post of the same
// wafer, with the stress of its id), and the bad inputs: illegal
// addresses, a half-sent frame, a client not on the allowlist, START while
// not READY, ABORT.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <thread>

#include <modbus.h>
#include <nlohmann/json.hpp>

#include "controller/controller.hpp"
#include "controller/plc_server.hpp"
#include "must.hpp"
#include "process.hpp"

namespace pmd::controller {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;
namespace fs = std::filesystem;

// Runs a command and returns its stdout (the test's own child, waited for).
std::string run(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) return out;
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  ::pclose(p);
  return out;
}

class Plc : public ::testing::Test {
 protected:
  void SetUp() override { open({}); }
  void open(PlcConfig cfg) {
    plc_.reset();
    controller_.reset();
    dir_ = fs::temp_directory_path() / ("pmd_plc_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    ControllerConfig c;
    c.state_dir = dir_;
    c.hardware = default_sim_hardware();
    c.hardware["sim"]["vblank_hz"] = 240;
    c.frame_timeout = 10000ms;
    controller_ = must(Controller::create(c), "controller");
    cfg.port = 0;  // a free port
    plc_ = must(PlcServer::start(*controller_, cfg), "plc");
  }
  void TearDown() override {
    plc_.reset();
    controller_.reset();
    fs::remove_all(dir_);
  }
  std::string mbpoll(const std::string& args) {
    return run(std::string("mbpoll -m tcp -a 1 -0 -1 -o 2 -p ") + std::to_string(plc_->port()) + " " + args + " 127.0.0.1 2>&1");
  }
  json plc_client(const std::string& wafer, int kind, bool abort = false) {
    const std::string out = run(std::string(PMD_SYSTEM_PYTHON) + " " + PMD_PLC_CLIENT + " " + std::to_string(plc_->port()) + " " + wafer +
                                " " + std::to_string(kind) + (abort ? " --abort-after-busy" : ""));
    try {
      return json::parse(out);
    } catch (const std::exception&) {
      ADD_FAILURE() << "plc_client printed: " << out;
      return json::object();
    }
  }

  fs::path dir_;
  std::unique_ptr<Controller> controller_;
  std::unique_ptr<PlcServer> plc_;
};

TEST_F(Plc, MbpollReadsTheTestValueInBothWordOrdersAndTheHeartbeat) {
  const std::string abcd = mbpoll("-t 3:float -B -r 5 -c 1");
  EXPECT_NE(abcd.find("[5]: \t123.45"), std::string::npos) << abcd;
  const std::string beat1 = mbpoll("-t 3 -r 4 -c 1");
  std::this_thread::sleep_for(2500ms);
  const std::string beat2 = mbpoll("-t 3 -r 4 -c 1");
  auto value = [](const std::string& s) {
    const auto p = s.find("[4]: \t");
    return p == std::string::npos ? -1 : std::stoi(s.substr(p + 6));
  };
  EXPECT_GE(value(beat2) - value(beat1), 2) << beat1 << beat2;
  PlcConfig cdab;
  cdab.word_order_cdab = true;
  open(cdab);
  const std::string swapped = mbpoll("-t 3:float -r 5 -c 1");  // mbpoll's default is CDAB
  EXPECT_NE(swapped.find("[5]: \t123.45"), std::string::npos) << swapped;
}

TEST_F(Plc, HandshakePreThenPostGivesTheStressOfTheWafer) {
  const json pre = plc_client("sim-300-200", 1);
  ASSERT_EQ(pre.value("done", false), true) << pre.dump();
  EXPECT_TRUE(pre["ready_before"].get<bool>());
  EXPECT_TRUE(pre["busy"].get<bool>());
  EXPECT_FALSE(pre["ready_while_busy"].get<bool>());
  EXPECT_EQ(pre["counter_delta"], 1);
  EXPECT_TRUE(pre["ready_after"].get<bool>());
  EXPECT_FALSE(pre["done_after"].get<bool>());
  EXPECT_TRUE(pre["stress_mean_mpa"].is_null());  // a pre has no stress: NaN in the registers
  const json post = plc_client("sim-300-200", 2);
  ASSERT_EQ(post.value("done", false), true) << post.dump();
  EXPECT_NEAR(post["stress_mean_mpa"].get<double>(), 200.0, 2.0);
  EXPECT_NEAR(post["sigma_x_mpa"].get<double>(), 200.0, 2.0);
  // What the PLC read is what the store holds (float32 of it).
  const auto rec = must(controller_->store().get(post["measurement_id"].get<std::int64_t>()), "record");
  EXPECT_EQ(rec.wafer_id, "sim-300-200");
  EXPECT_EQ(rec.lot, "LOT-A");
  EXPECT_EQ(rec.slot, 7);
  EXPECT_EQ(static_cast<float>(*rec.stress_mean_mpa), static_cast<float>(post["stress_mean_mpa"].get<double>()));
}

TEST_F(Plc, AbortEndsInErrorUntilReset) {
  const json r = plc_client("sim-300-50", 0, true);
  EXPECT_TRUE(r.value("error", false)) << r.dump();
  EXPECT_EQ(r["error_code"], code(Fault::kAbortedByOperator));
  EXPECT_TRUE(r.value("ready_after_reset", false));
}

TEST_F(Plc, IllegalAddressesAndWritesToInputsAreRefused) {
  modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(c), 0);
  modbus_set_slave(c, 1);
  std::uint16_t regs[4] = {};
  EXPECT_EQ(modbus_read_input_registers(c, 22, 1, regs), -1);  // one past the map
  EXPECT_EQ(errno, EMBXILADD);
  EXPECT_EQ(modbus_write_register(c, 27, 1), -1);
  EXPECT_EQ(errno, EMBXILADD);
  EXPECT_EQ(modbus_write_bit(c, 3, 1), -1);
  EXPECT_EQ(errno, EMBXILADD);
  EXPECT_EQ(modbus_read_input_registers(c, 5, 2, regs), 2);  // and the server still answers
  modbus_set_slave(c, 9);  // another unit id
  EXPECT_EQ(modbus_read_input_registers(c, 5, 2, regs), -1);
  modbus_close(c);
  modbus_free(c);
}

TEST_F(Plc, AHalfSentFrameStallsNoOneElse) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(plc_->port()));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  const unsigned char part[3] = {0x00, 0x01, 0x00};  // 3 of a 12-byte request
  ASSERT_EQ(::write(fd, part, sizeof part), 3);
  const auto t0 = std::chrono::steady_clock::now();
  const std::string v = mbpoll("-t 3:float -B -r 5 -c 1");
  EXPECT_NE(v.find("123.45"), std::string::npos) << v;
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 1500ms);
  ::close(fd);
}

TEST_F(Plc, ClientsNotOnTheAllowlistAreClosed) {
  PlcConfig cfg;
  cfg.allowlist = {"10.1.2.3"};
  open(cfg);
  const std::string v = mbpoll("-t 3:float -B -r 5 -c 1");
  EXPECT_EQ(v.find("123.45"), std::string::npos) << v;
}

TEST_F(Plc, StartWhileNotReadyIsIgnoredAndCounted) {
  modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(c), 0);
  modbus_set_slave(c, 1);
  // A bad kind puts the server in ERROR: not READY.
  std::uint16_t hr[27] = {};
  hr[0] = 1;
  hr[2] = ('s' << 8) | 'i';
  hr[3] = ('m' << 8) | '-';
  hr[26] = 9;
  ASSERT_EQ(modbus_write_registers(c, 0, 27, hr), 27);
  ASSERT_EQ(modbus_write_bit(c, 0, 1), 1);
  std::this_thread::sleep_for(200ms);
  std::uint16_t ir[2] = {};
  std::uint8_t di[6] = {};
  ASSERT_EQ(modbus_read_input_bits(c, 0, 6, di), 6);
  ASSERT_EQ(modbus_read_input_registers(c, 0, 2, ir), 2);
  EXPECT_EQ(di[3], 1);  // ERROR
  EXPECT_EQ(ir[1], code(Fault::kKindInvalid));
  ASSERT_EQ(modbus_write_bit(c, 0, 0), 1);
  std::this_thread::sleep_for(100ms);  // a level must hold for a scan of the server (20 ms) to be seen
  ASSERT_EQ(modbus_write_bit(c, 0, 1), 1);  // START again, not READY
  std::this_thread::sleep_for(200ms);
  ASSERT_EQ(modbus_read_input_registers(c, 0, 2, ir), 2);
  EXPECT_EQ(ir[1], code(Fault::kStartWhileNotReady));
  modbus_close(c);
  modbus_free(c);
}

}  // namespace
}  // namespace pmd::controller
