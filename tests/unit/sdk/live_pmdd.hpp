// A live pmdd for the SDK's tests: its own state directory under /tmp (a
// Unix socket path must stay under 108 bytes), no PLC server and no TCP
// listener (parallel tests share no port), ready once its socket answers
// GetInfo (asked through `answers`, so that a test of the C API checks it
// with the C API alone); stopped with SIGTERM, as systemd stops it, and killed only if
// it does not end within 15 s.
#pragma once

#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <fstream>
#include <string>
#include <thread>

#include "process.hpp"

namespace pmd::test {

// How a LivePmdd starts.
struct LiveOptions {
  // The config file's text.
  std::string config = R"({"plc": false, "api": {"tcp": ""}})";
  // Where config.json, the log and state/ go; empty: a new directory under
  // /tmp, removed at the end. A directory given is the caller's (a second
  // pmdd on the first one's state, e.g.).
  std::filesystem::path dir;
};

class LivePmdd {
 public:
  // `answers(target)`: true once GetInfo answers on the socket.
  explicit LivePmdd(const std::function<bool(const std::string&)>& answers, const LiveOptions& options = {}) {
    if (options.dir.empty()) {
      char tmpl[] = "/tmp/pmd-sdk-XXXXXX";
      if (::mkdtemp(tmpl) == nullptr) throw std::runtime_error("mkdtemp failed");
      dir_ = tmpl;
      owned_ = true;
    } else {
      dir_ = options.dir;
      std::filesystem::create_directories(dir_);
    }
    state_ = dir_ / "state";
    std::ofstream(dir_ / "config.json") << options.config;
    const char* other = std::getenv("PMD_SDK_TEST_PMDD");
    const std::string pmdd = other != nullptr && *other != 0 ? other : PMD_PMDD;
    const std::string log = (dir_ / "pmdd.log").string();
    // Through sh for the log redirection; exec keeps the pid pmdd's.
    process_ = std::make_unique<ChildProcess>(std::vector<std::string>{
        "/bin/sh", "-c", "exec \"$0\" --config \"$1\" --state-dir \"$2\" >\"$3\" 2>&1", pmdd, (dir_ / "config.json").string(),
        state_.string(), log});
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < until) {
      if (std::filesystem::exists(socket_path()) && answers(target())) {
        ready_ = true;
        return;
      }
      if (!process_->running()) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  ~LivePmdd() {
    stop();
    std::error_code ec;
    if (owned_ && std::getenv("PMD_SDK_TEST_KEEP") == nullptr) std::filesystem::remove_all(dir_, ec);
  }
  LivePmdd(const LivePmdd&) = delete;
  LivePmdd& operator=(const LivePmdd&) = delete;

  // True when pmdd answered GetInfo.
  bool ready() const { return ready_; }
  // SIGTERM, then up to 15 s for pmdd to end; true when it ended by itself.
  bool stop() {
    if (!process_) return true;
    process_->signal(SIGTERM);
    bool ended = false;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(15);
    while (std::chrono::steady_clock::now() < until) {
      if (!process_->running()) {
        ended = true;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    process_.reset();  // kills it if it is still there
    return ended;
  }

  // SIGKILL: pmdd dies as in a crash, nothing said to its clients.
  void kill() {
    if (!process_) return;
    process_->signal(SIGKILL);
    process_.reset();
  }

  const std::filesystem::path& dir() const { return dir_; }
  const std::filesystem::path& state_dir() const { return state_; }
  std::filesystem::path socket_path() const { return state_ / "pmdd.sock"; }
  std::string target() const { return "unix:" + socket_path().string(); }
  std::string log() const {
    std::ifstream in(dir_ / "pmdd.log");
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }

 private:
  std::filesystem::path dir_, state_;
  std::unique_ptr<ChildProcess> process_;
  bool ready_ = false;
  bool owned_ = false;
};

}  // namespace pmd::test
