// pmdd's PLC server with real Modbus clients started by the test: mbpoll
// (Debian's Modbus master) for the test value in both word orders and the
// heartbeat, a pymodbus PLC for the handshake (pre, then post of the same
// wafer, with the stress of its id), and the bad inputs: illegal
// addresses, a half-sent frame, a client not on the allowlist, START while
// not READY, ABORT.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <poll.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <sys/wait.h>
#include <filesystem>
#include <thread>
#include <vector>

#include <modbus.h>
#include <nlohmann/json.hpp>

#include "controller/controller.hpp"
#include "controller/plc_server.hpp"
#include "calibration_sample.hpp"
#include "dataset/calibration_file.hpp"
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


// A raw Modbus TCP exchange: sends `frame`, returns what the server answers
// within `wait` (empty if it answers nothing or closes).
std::vector<unsigned char> raw_exchange(int port, const std::vector<unsigned char>& frame, std::chrono::milliseconds wait = 1000ms) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::vector<unsigned char> out;
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
      ::write(fd, frame.data(), frame.size()) == static_cast<ssize_t>(frame.size())) {
    timeval tv{};
    tv.tv_sec = static_cast<time_t>(wait.count() / 1000);
    tv.tv_usec = static_cast<suseconds_t>((wait.count() % 1000) * 1000);
    ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    unsigned char buf[512];
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n > 0) out.assign(buf, buf + n);
  }
  ::close(fd);
  return out;
}

// A connection to the PLC server from `from` (a loopback address: any of
// 127.0.0.0/8 is this host), or -1.
int connect_from(const char* from, int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in local{};
  local.sin_family = AF_INET;
  ::inet_pton(AF_INET, from, &local.sin_addr);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&local), sizeof local) != 0 ||
      ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// Reads what arrives within `wait`: the bytes, or "closed" when the server
// ended the connection, or "silent".
std::string read_within(int fd, std::chrono::milliseconds wait) {
  pollfd p{fd, POLLIN, 0};
  if (::poll(&p, 1, static_cast<int>(wait.count())) <= 0) return "silent";
  unsigned char buf[512];
  const ssize_t n = ::read(fd, buf, sizeof buf);
  if (n <= 0) return "closed";
  return std::string(reinterpret_cast<const char*>(buf), static_cast<std::size_t>(n));
}

// An MBAP header (transaction 7, protocol 0, unit 1) before `pdu`, with the
// length field as given (the true one unless a test lies).
std::vector<unsigned char> mbap(std::vector<unsigned char> pdu, int length = -1) {
  const int len = length >= 0 ? length : static_cast<int>(pdu.size()) + 1;
  // Built byte by byte: GCC 12's -Warray-bounds misreads a vector insert here.
  std::vector<unsigned char> f;
  f.reserve(7 + pdu.size());
  for (int b : {0x00, 0x07, 0x00, 0x00}) f.push_back(static_cast<unsigned char>(b));
  f.push_back(static_cast<unsigned char>(len >> 8));
  f.push_back(static_cast<unsigned char>(len & 0xff));
  f.push_back(0x01);
  for (unsigned char b : pdu) f.push_back(b);
  return f;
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
    if (controller_) {
      EXPECT_EQ(controller_->unexpected_transitions(), 0u);  // every change one of the state table's
    }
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

TEST_F(Plc, HandshakePrePostThenSingleGiveTheStoredResults) {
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
  // Every result register is the stored record's value as float32; NaN
  // (JSON null) where the record has none.
  auto same = [](const std::optional<double>& stored, const json& read, const char* what) {
    SCOPED_TRACE(what);
    if (!stored) {
      EXPECT_TRUE(read.is_null()) << read;
      return;
    }
    ASSERT_FALSE(read.is_null());
    EXPECT_EQ(static_cast<float>(*stored), static_cast<float>(read.get<double>()));
  };
  same(rec.stress_mean_mpa, post["stress_mean_mpa"], "stress mean");
  same(rec.stress_x_center_mpa, post["sigma_x_mpa"], "sigma x");
  same(rec.stress_y_center_mpa, post["sigma_y_mpa"], "sigma y");
  same(rec.bow_um, post["bow_um"], "bow");
  same(rec.warp_um, post["warp_um"], "warp");
  same(rec.radius_m, post["radius_m"], "radius");
  // The third sequence: a single measurement (shape only, no stress).
  const json single = plc_client("sim-300-80", 0);
  ASSERT_EQ(single.value("done", false), true) << single.dump();
  EXPECT_EQ(single["counter_delta"], 1);
  const auto srec = must(controller_->store().get(single["measurement_id"].get<std::int64_t>()), "record");
  EXPECT_EQ(srec.kind, MeasurementKind::kSingle);
  EXPECT_FALSE(srec.stress_mean_mpa.has_value());
  same(srec.stress_mean_mpa, single["stress_mean_mpa"], "single: stress mean");
  same(srec.bow_um, single["bow_um"], "single: bow");
  same(srec.warp_um, single["warp_um"], "single: warp");
  same(srec.radius_m, single["radius_m"], "single: radius");
  EXPECT_EQ(single["judgement"], 1 + (srec.judgement == Judgement::kPass ? 0 : srec.judgement == Judgement::kFail ? 1 : -1));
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

TEST_F(Plc, MalformedFramesAreAnsweredOrDroppedAndTheServerServes) {
  const int port = plc_->port();
  // An unknown function code: exception 01 (illegal function).
  auto r = raw_exchange(port, mbap({0x55, 0x00, 0x00}));
  ASSERT_EQ(r.size(), 9u);
  EXPECT_EQ(r[7], 0x55 | 0x80);
  EXPECT_EQ(r[8], 0x01);
  // 2000 input registers at once (a request holds at most 125): exception 03.
  r = raw_exchange(port, mbap({0x04, 0x00, 0x00, 0x07, 0xD0}));
  ASSERT_EQ(r.size(), 9u);
  EXPECT_EQ(r[7], 0x04 | 0x80);
  EXPECT_EQ(r[8], 0x03);
  // 2000 holding registers written: the byte count cannot match; refused.
  r = raw_exchange(port, mbap({0x10, 0x00, 0x00, 0x07, 0xD0, 0x04, 0x00, 0x01, 0x00, 0x02}));
  ASSERT_FALSE(r.empty());
  EXPECT_EQ(r[7] & 0x80, 0x80);
  // A header whose length disagrees with its frame (shorter, longer) or
  // whose protocol id is not 0: the framing is lost, the connection closed
  // without an answer, and never a hang.
  for (int length : {2, 200}) {
    SCOPED_TRACE(length);
    EXPECT_TRUE(raw_exchange(port, mbap({0x04, 0x00, 0x05, 0x00, 0x02}, length), 500ms).empty());
  }
  auto foreign = mbap({0x04, 0x00, 0x05, 0x00, 0x02});
  foreign[3] = 0x01;
  EXPECT_TRUE(raw_exchange(port, foreign, 500ms).empty());
  // The same frame with its true header is answered: two registers.
  r = raw_exchange(port, mbap({0x04, 0x00, 0x05, 0x00, 0x02}));
  ASSERT_EQ(r.size(), 13u);
  EXPECT_EQ(r[7], 0x04);
  EXPECT_EQ(r[8], 4);
  // Nothing of that reached the registers, and the server answers at once.
  const auto t0 = std::chrono::steady_clock::now();
  const std::string v = mbpoll("-t 3:float -B -r 5 -c 1");
  EXPECT_NE(v.find("123.45"), std::string::npos) << v;
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 1500ms);
  EXPECT_EQ(controller_->status().state, State::kReady);
  EXPECT_TRUE(must(controller_->store().query({}), "query").empty());  // no measurement started by accident
}

TEST_F(Plc, AnUnknownRecipeNumberOrANonAsciiWaferIdIsAnErrorWithItsCode) {
  modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(c), 0);
  modbus_set_slave(c, 1);
  struct Case {
    std::uint16_t recipe;
    std::uint16_t wafer0;
    Fault fault;
  };
  // Recipe 77 is mapped to nothing; 0xC3A9 is "é" in UTF-8, not ASCII.
  for (const Case k : {Case{77, ('s' << 8) | 'i', Fault::kRecipeNotFound}, Case{1, 0xC3A9, Fault::kWaferIdInvalid}}) {
    SCOPED_TRACE(static_cast<int>(k.fault));
    std::uint16_t hr[27] = {};
    hr[0] = k.recipe;
    hr[2] = k.wafer0;
    hr[3] = ('m' << 8) | '-';
    ASSERT_EQ(modbus_write_registers(c, 0, 27, hr), 27);
    ASSERT_EQ(modbus_write_bit(c, 0, 1), 1);
    std::uint8_t di[6] = {};
    std::uint16_t ir[3] = {};
    for (int i = 0; i < 250 && di[3] == 0; ++i) {
      std::this_thread::sleep_for(20ms);
      ASSERT_EQ(modbus_read_input_bits(c, 0, 6, di), 6);
    }
    ASSERT_EQ(modbus_read_input_registers(c, 0, 3, ir), 3);
    EXPECT_EQ(di[3], 1);  // ERROR
    EXPECT_EQ(di[1], 0);  // never BUSY
    EXPECT_EQ(ir[1], code(k.fault));
    EXPECT_EQ(ir[2], 0);  // no result counted
    ASSERT_EQ(modbus_write_bit(c, 0, 0), 1);
    ASSERT_EQ(modbus_write_bit(c, 2, 1), 1);  // RESET_ERROR
    for (int i = 0; i < 250 && di[0] == 0; ++i) {
      std::this_thread::sleep_for(20ms);
      ASSERT_EQ(modbus_read_input_bits(c, 0, 6, di), 6);
    }
    EXPECT_EQ(di[0], 1);  // READY again
    ASSERT_EQ(modbus_write_bit(c, 2, 0), 1);
    std::this_thread::sleep_for(150ms);
  }
  // Nothing was stored.
  EXPECT_TRUE(must(controller_->store().query({}), "query").empty());
  modbus_close(c);
  modbus_free(c);
}

TEST_F(Plc, TwoPlcsWritingAtOnceNeverMixTheirFrames) {
  // Each writes its whole wafer id in one request, at least 300 times and
  // until a third client has read the registers 100 times meanwhile (on a
  // loaded machine 300 writes can pass before it reads twice); a request
  // is applied whole, so the registers always hold one id or the other,
  // never a mix, and every request is answered.
  std::atomic<int> reads{0};
  auto writer = [&](char letter, int* sent, int* answered) {
    modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
    if (modbus_connect(c) != 0) return;
    modbus_set_slave(c, 1);
    std::uint16_t id[16];
    for (auto& r : id) r = static_cast<std::uint16_t>((letter << 8) | letter);
    for (int i = 0; (i < 300 || reads < 100) && i < 100000; ++i) {
      ++*sent;
      if (modbus_write_registers(c, 2, 16, id) == 16) ++*answered;
    }
    modbus_close(c);
    modbus_free(c);
  };
  int a = 0, b = 0, sent_a = 0, sent_b = 0, mixed = 0;
  std::atomic<bool> done{false};
  std::thread reader([&] {
    modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
    if (modbus_connect(c) != 0) return;
    modbus_set_slave(c, 1);
    std::uint16_t got[16];
    while (!done) {
      if (modbus_read_registers(c, 2, 16, got) != 16) continue;
      ++reads;
      for (int k = 1; k < 16; ++k)
        if (got[k] != got[0]) {
          ++mixed;
          break;
        }
    }
    modbus_close(c);
    modbus_free(c);
  });
  std::thread ta(writer, 'A', &sent_a, &a), tb(writer, 'B', &sent_b, &b);
  ta.join();
  tb.join();
  done = true;
  reader.join();
  EXPECT_GE(sent_a, 300);
  EXPECT_GE(sent_b, 300);
  EXPECT_EQ(a, sent_a);
  EXPECT_EQ(b, sent_b);
  EXPECT_GE(reads, 100);
  EXPECT_EQ(mixed, 0);
}

TEST_F(Plc, APlcThatDisconnectsMidSequenceFindsItDoneWhenItReturns) {
  modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(c), 0);
  modbus_set_slave(c, 1);
  std::uint16_t hr[27] = {};
  hr[0] = 1;
  const char* id = "sim-300-80";
  for (int k = 0; k < 10; k += 2) hr[2 + k / 2] = static_cast<std::uint16_t>((id[k] << 8) | (k + 1 < 10 ? id[k + 1] : 0));
  ASSERT_EQ(modbus_write_registers(c, 0, 27, hr), 27);
  ASSERT_EQ(modbus_write_bit(c, 0, 1), 1);
  std::uint8_t di[6] = {};
  for (int i = 0; i < 100 && di[1] == 0; ++i) {
    std::this_thread::sleep_for(20ms);
    ASSERT_EQ(modbus_read_input_bits(c, 0, 6, di), 6);
  }
  ASSERT_EQ(di[1], 1);  // BUSY
  // START again while BUSY (a new rising edge): ignored and counted (406),
  // the running measurement goes on.
  // Each level held for several of the server's 20 ms scans, so that a
  // loaded machine's late scan still sees both edges.
  ASSERT_EQ(modbus_write_bit(c, 0, 0), 1);
  std::this_thread::sleep_for(150ms);
  ASSERT_EQ(modbus_write_bit(c, 0, 1), 1);
  std::this_thread::sleep_for(150ms);
  std::uint16_t err[2] = {};
  ASSERT_EQ(modbus_read_input_registers(c, 0, 2, err), 2);
  EXPECT_EQ(err[1], code(Fault::kStartWhileNotReady));
  ASSERT_EQ(modbus_read_input_bits(c, 0, 6, di), 6);
  EXPECT_EQ(di[1], 1);  // still BUSY
  EXPECT_EQ(di[3], 0);  // and not in ERROR
  modbus_close(c);      // the PLC goes away mid-measurement
  modbus_free(c);
  // It comes back (a new connection) and finds the measurement DONE, with
  // its result counted, then completes the handshake.
  std::this_thread::sleep_for(2s);
  modbus_t* d = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(d), 0);
  modbus_set_slave(d, 1);
  di[2] = 0;
  for (int i = 0; i < 3000 && di[2] == 0; ++i) {
    std::this_thread::sleep_for(50ms);
    ASSERT_EQ(modbus_read_input_bits(d, 0, 6, di), 6);
  }
  std::uint16_t ir[3] = {};
  ASSERT_EQ(modbus_read_input_registers(d, 0, 3, ir), 3);
  EXPECT_EQ(di[2], 1) << "DONE";
  EXPECT_EQ(ir[0], 4);  // state done
  EXPECT_EQ(ir[2], 1);  // one result
  ASSERT_EQ(modbus_write_bit(d, 0, 0), 1);  // START cleared
  for (int i = 0; i < 100 && di[0] == 0; ++i) {
    std::this_thread::sleep_for(20ms);
    ASSERT_EQ(modbus_read_input_bits(d, 0, 6, di), 6);
  }
  EXPECT_EQ(di[0], 1);  // READY
  EXPECT_EQ(di[2], 0);
  modbus_close(d);
  modbus_free(d);
}

TEST_F(Plc, PmdctlShowsTheLiveRegistersInBothWordOrders) {
  const std::string base = std::string(PMD_PMDCTL) + " plc --plc 127.0.0.1:" + std::to_string(plc_->port());
  auto read = [&](const std::string& extra) {
    const std::string out = run(base + " --json" + extra + " 2>&1");
    try {
      return json::parse(out);
    } catch (const std::exception&) {
      ADD_FAILURE() << "pmdctl printed: " << out;
      return json::object();
    }
  };
  const json j = read("");
  ASSERT_TRUE(j.contains("status")) << j;
  EXPECT_NEAR(j["status"]["test_value"].get<double>(), 123.45, 1e-4);
  EXPECT_EQ(j["status"]["state"], "ready");
  EXPECT_EQ(j["inputs"]["ready"], true);
  EXPECT_EQ(j["inputs"]["busy"], false);
  EXPECT_EQ(j["coils"]["start"], false);
  // The heartbeat advances between two reads a second and a half apart.
  std::this_thread::sleep_for(1500ms);
  EXPECT_GT(read("")["status"]["heartbeat"].get<int>(), j["status"]["heartbeat"].get<int>());
  // Parameters written by a PLC are shown decoded.
  modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(c), 0);
  modbus_set_slave(c, 1);
  std::uint16_t hr[27] = {};
  hr[0] = 1;
  hr[1] = 12;
  hr[2] = ('W' << 8) | '1';
  hr[18] = ('L' << 8) | '9';
  hr[26] = 2;
  ASSERT_EQ(modbus_write_registers(c, 0, 27, hr), 27);
  modbus_close(c);
  modbus_free(c);
  const json p = read("")["parameters"];
  EXPECT_EQ(p["wafer_id"], "W1");
  EXPECT_EQ(p["lot"], "L9");
  EXPECT_EQ(p["slot"], 12);
  EXPECT_EQ(p["kind"], "post");
  // A server in CDAB order reads right only with --word-order CDAB.
  PlcConfig cdab;
  cdab.word_order_cdab = true;
  open(cdab);
  const std::string cdab_base = std::string(PMD_PMDCTL) + " plc --plc 127.0.0.1:" + std::to_string(plc_->port());
  const json right = json::parse(run(cdab_base + " --json --word-order CDAB"));
  EXPECT_NEAR(right["status"]["test_value"].get<double>(), 123.45, 1e-4);
  const json wrong = json::parse(run(cdab_base + " --json"));
  EXPECT_FALSE(std::abs(wrong["status"]["test_value"].get<double>() - 123.45) < 1);
  // A person's view, and the bad inputs: exit 3 with nothing listening or
  // another unit id, 2 for a bad address or word order.
  const std::string text = run(cdab_base + " --word-order CDAB");
  EXPECT_NE(text.find("test_value=123.45"), std::string::npos) << text;
  EXPECT_NE(text.find("state=ready"), std::string::npos) << text;
  auto exit_code = [](const std::string& cmd) { return WEXITSTATUS(std::system((cmd + " >/dev/null 2>&1").c_str())); };
  EXPECT_EQ(exit_code(cdab_base + " --unit 9"), 3);
  EXPECT_EQ(exit_code(std::string(PMD_PMDCTL) + " plc --plc 127.0.0.1:1"), 3);
  EXPECT_EQ(exit_code(std::string(PMD_PMDCTL) + " plc --plc nowhere"), 2);
  EXPECT_EQ(exit_code(cdab_base + " --word-order BADC"), 2);
}

// A request for another unit id than the server's: the gateway-target
// exception (0x0B), and the connection goes on.
TEST_F(Plc, AForeignUnitIdIsAnsweredWithTheGatewayTargetException) {
  auto frame = mbap({0x04, 0x00, 0x05, 0x00, 0x02});
  frame[6] = 0x02;  // unit 2; the server is unit 1
  const auto r = raw_exchange(plc_->port(), frame);
  ASSERT_EQ(r.size(), 9u);
  EXPECT_EQ(r[6], 0x02);
  EXPECT_EQ(r[7], 0x04 | 0x80);
  EXPECT_EQ(r[8], 0x0B);
}

// With an allowlist, a client on it is served and one off it (another
// loopback address) is closed before a byte is read.
TEST_F(Plc, TheAllowlistServesItsClientsAndClosesTheOthers) {
  PlcConfig cfg;
  cfg.allowlist = {"127.0.0.1"};
  open(cfg);
  const std::string v = mbpoll("-t 3:float -B -r 5 -c 1");
  EXPECT_NE(v.find("123.45"), std::string::npos) << v;
  const int other = connect_from("127.0.0.2", plc_->port());
  ASSERT_GE(other, 0);
  const auto frame = mbap({0x04, 0x00, 0x05, 0x00, 0x02});
  (void)::write(other, frame.data(), frame.size());
  EXPECT_EQ(read_within(other, 2000ms), "closed");
  ::close(other);
}

// A frame begun and left unfinished: the connection is closed once the
// indication timeout has passed, not held.
TEST_F(Plc, AFrameLeftUnfinishedIsClosedAfterTheIndicationTimeout) {
  PlcConfig cfg;
  cfg.indication_timeout = 300ms;
  open(cfg);
  const int fd = connect_from("127.0.0.1", plc_->port());
  ASSERT_GE(fd, 0);
  const unsigned char part[3] = {0x00, 0x01, 0x00};
  ASSERT_EQ(::write(fd, part, sizeof part), 3);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(read_within(fd, 3000ms), "closed");
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(took, 250ms);
  EXPECT_LT(took, 2000ms);
  ::close(fd);
}

// Every slot taken: a new PLC connection is served, and the connection
// idle for longest is the one closed to make room.
TEST_F(Plc, WithEverySlotTakenTheConnectionIdleLongestMakesRoom) {
  PlcConfig cfg;
  cfg.max_connections = 2;
  open(cfg);
  const auto request = mbap({0x04, 0x00, 0x05, 0x00, 0x02});
  auto ask = [&](int fd) {
    if (::write(fd, request.data(), request.size()) != static_cast<ssize_t>(request.size())) return std::string("write failed");
    return read_within(fd, 2000ms);
  };
  const int oldest = connect_from("127.0.0.1", plc_->port());
  ASSERT_GE(oldest, 0);
  ASSERT_EQ(ask(oldest).size(), 13u);
  std::this_thread::sleep_for(50ms);
  const int recent = connect_from("127.0.0.1", plc_->port());
  ASSERT_GE(recent, 0);
  ASSERT_EQ(ask(recent).size(), 13u);
  std::this_thread::sleep_for(50ms);
  const int fresh = connect_from("127.0.0.1", plc_->port());
  ASSERT_GE(fresh, 0);
  EXPECT_EQ(ask(fresh).size(), 13u) << "the new connection is served";
  EXPECT_EQ(read_within(oldest, 2000ms), "closed") << "the one idle longest made room";
  EXPECT_EQ(ask(recent).size(), 13u) << "the other one is still served";
  for (int fd : {oldest, recent, fresh}) ::close(fd);
}

// A PLC that reads DONE and never clears START: after done_timeout_ms the
// server goes back to READY with the error code 603 handshake_timeout
// (docs/plc-register-map.md), rather than holding DONE for ever, and the
// next measurement needs a new rising edge of START.
TEST_F(Plc, APlcThatNeverClearsStartAfterDoneGetsTheHandshakeTimeout) {
  PlcConfig cfg;
  cfg.done_timeout = 300ms;
  open(cfg);
  modbus_t* c = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(c), 0);
  modbus_set_slave(c, 1);
  std::uint16_t hr[plc::kHrs] = {};
  hr[plc::kHrRecipe] = 1;
  const std::string wafer = "sim-300-200";
  for (std::size_t i = 0; i < wafer.size(); i += 2)
    hr[plc::kHrWaferId + i / 2] = static_cast<std::uint16_t>(wafer[i] << 8 | (i + 1 < wafer.size() ? wafer[i + 1] : 0));
  hr[plc::kHrKind] = 1;  // pre
  ASSERT_EQ(modbus_write_registers(c, 0, plc::kHrs, hr), plc::kHrs);
  ASSERT_EQ(modbus_write_bit(c, plc::kCoilStart, 1), 1);
  std::uint8_t di[plc::kDis] = {};
  std::uint16_t ir[2] = {};
  const auto deadline = std::chrono::steady_clock::now() + 600s;
  do {
    std::this_thread::sleep_for(50ms);
    ASSERT_EQ(modbus_read_input_bits(c, 0, plc::kDis, di), plc::kDis);
  } while (di[plc::kDiDone] == 0 && di[plc::kDiError] == 0 && std::chrono::steady_clock::now() < deadline);
  ASSERT_EQ(di[plc::kDiDone], 1) << "the measurement did not end done";
  const auto done_at = std::chrono::steady_clock::now();
  ASSERT_EQ(modbus_read_input_registers(c, 0, 2, ir), 2);
  EXPECT_EQ(ir[plc::kIrError], 0) << "an error code while DONE";
  do {  // START stays high
    std::this_thread::sleep_for(20ms);
    ASSERT_EQ(modbus_read_input_bits(c, 0, plc::kDis, di), plc::kDis);
  } while (di[plc::kDiDone] == 1 && std::chrono::steady_clock::now() - done_at < 5s);
  const auto took = std::chrono::steady_clock::now() - done_at;
  ASSERT_EQ(di[plc::kDiDone], 0) << "DONE held 5 s after it rose, START never cleared";
  EXPECT_GE(took, 250ms);
  EXPECT_EQ(di[plc::kDiReady], 1);
  EXPECT_EQ(di[plc::kDiError], 0);
  ASSERT_EQ(modbus_read_input_registers(c, 0, 2, ir), 2);
  EXPECT_EQ(ir[plc::kIrError], code(Fault::kHandshakeTimeout));
  EXPECT_EQ(ir[plc::kIrError], 603);
  // START still high is not a new start: nothing more is measured.
  std::this_thread::sleep_for(300ms);
  ASSERT_EQ(modbus_read_input_bits(c, 0, plc::kDis, di), plc::kDis);
  EXPECT_EQ(di[plc::kDiBusy], 0);
  EXPECT_EQ(must(controller_->store().query({}), "query").size(), 1u);
  modbus_close(c);
  modbus_free(c);
}

// CALIBRATION_VALID follows the active calibration: 1 while it is within
// calibration_max_age_days, 0 once it has aged past it while pmdd runs.
TEST_F(Plc, CalibrationValidFallsWhenTheActiveCalibrationGoesStale) {
  plc_.reset();
  controller_.reset();
  fs::create_directories(dir_);
  const CalibrationFile cal = test::sample_calibration_made_now();
  must(write_calibration_file(dir_ / "cal.json", cal), "write");
  ControllerConfig c;
  c.state_dir = dir_ / "state";
  c.hardware = default_sim_hardware();
  c.calibration = dir_ / "cal.json";
  c.calibration_max_age_days = 3.0 / 86400.0;
  controller_ = must(Controller::create(c), "controller");
  PlcConfig cfg;
  cfg.port = 0;
  plc_ = must(PlcServer::start(*controller_, cfg), "plc");
  modbus_t* m = modbus_new_tcp("127.0.0.1", plc_->port());
  ASSERT_EQ(modbus_connect(m), 0);
  modbus_set_slave(m, 1);
  std::uint8_t di[plc::kDis] = {};
  ASSERT_EQ(modbus_read_input_bits(m, 0, plc::kDis, di), plc::kDis);
  EXPECT_EQ(di[plc::kDiCalibrationValid], 1);
  std::this_thread::sleep_for(4500ms);
  ASSERT_EQ(modbus_read_input_bits(m, 0, plc::kDis, di), plc::kDis);
  EXPECT_EQ(di[plc::kDiCalibrationValid], 0);
  modbus_close(m);
  modbus_free(m);
}

}  // namespace
}  // namespace pmd::controller
