// pmdd: the tool's controller daemon (docs/config.md). Builds the object
// graph from the config and waits for SIGTERM; everything else is the
// controller's (firmware/controller).
//
//   pmdd [--config FILE] [--state-dir DIR] | --check-config FILE | --version
//
// With no config every device is simulated: the embedded default tool.
#include <signal.h>
#include <systemd/sd-daemon.h>

#include <condition_variable>
#include <mutex>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include "controller/daemon_log.hpp"

#include "api/server.hpp"
#include "base/version.hpp"
#include "controller/allocator.hpp"
#include "controller/controller.hpp"
#include "controller/plc_server.hpp"
#include "json/json_fields.hpp"

namespace {

// pmdd --check-config FILE: the check Config.Set makes (docs/config.md).
int check_config_file(const std::string& file) {
  auto d = pmd::jf::read_json_file(file);
  pmd::Status st = d.ok() ? pmd::api::check_config_document(*d, file, "/var/lib/pmdd") : pmd::Status(d.error());
  if (!st.ok()) {
    std::fprintf(stderr, "pmdd: %s\n", st.error().message().c_str());
    return 2;
  }
  std::printf("%s: valid (the devices are opened only when pmdd starts)\n", file.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  pmd::controller::configure_runtime(argv);  // may re-execute pmdd once, so first of all
  CLI::App app{"pmdd: phase-measuring deflectometry controller daemon"};
  app.set_version_flag("--version", pmd::version_line("pmdd"));
  std::string config_file, state_dir, check_file;
  app.add_option("--config", config_file, "config file (JSON, docs/config.md); none: the simulated tool");
  app.add_option("--check-config", check_file,
                 "check a config file as pmdd reads it at start, without opening the devices, and exit (0: valid, 2: not)");
  app.add_option("--state-dir", state_dir, "where results, recipes and the index live (overrides the config)");
  CLI11_PARSE(app, argc, argv);
  if (!check_file.empty()) return check_config_file(check_file);

  // SIGTERM and SIGINT are taken in order by the main thread (sigwait), not
  // in a handler: shutting down runs the controller's normal safe path.
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGTERM);
  sigaddset(&stop, SIGINT);
  // PMDD_TEST_HOOKS=wedge: SIGUSR2 wedges the controller (the systemd test's
  // watchdog case, tests/python/test_systemd.py); unset, SIGUSR2 is not taken.
  const char* hooks = std::getenv("PMDD_TEST_HOOKS");
  const bool wedge_hook = hooks != nullptr && std::string(hooks) == "wedge";
  if (wedge_hook) sigaddset(&stop, SIGUSR2);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);  // before any thread starts, so all inherit it

  nlohmann::json doc = nlohmann::json::object();
  if (!config_file.empty()) {
    auto d = pmd::jf::read_json_file(config_file);
    if (!d.ok()) {
      std::fprintf(stderr, "pmdd: %s\n", d.error().message().c_str());
      return 2;
    }
    doc = pmd::controller::strip_comments(*d);
  }
  // The log first, so that everything after it goes where it says.
  auto log = pmd::controller::log_config_from_json(pmd::jf::optional_member(doc, "log"), config_file.empty() ? "log" : pmd::jf::join(config_file, "log"));
  if (!log.ok()) {
    std::fprintf(stderr, "pmdd: %s\n", log.error().message().c_str());
    return 2;
  }
  pmd::controller::configure_logging(*log);
  auto config = pmd::controller::controller_config_from_json(pmd::controller::controller_part(doc), config_file.empty() ? "config" : config_file);
  if (!config.ok()) {
    std::fprintf(stderr, "pmdd: %s\n", config.error().message().c_str());
    return 2;
  }
  if (!state_dir.empty()) config->state_dir = state_dir;
  if (config->state_dir.empty()) {
    const char* s = std::getenv("STATE_DIRECTORY");  // systemd's StateDirectory=
    config->state_dir = s != nullptr ? s : "/var/lib/pmdd";
  }
  auto controller = pmd::controller::Controller::create(*config);
  if (!controller.ok()) {
    pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->error("{}", controller.error().message());
    return 1;
  }
  // The PLC's Modbus TCP server: on by default (127.0.0.1:1502), off with "plc": false.
  std::unique_ptr<pmd::controller::PlcServer> plc;
  const bool plc_off = doc.contains("plc") && doc["plc"].is_boolean() && !doc["plc"].get<bool>();
  if (!plc_off) {
    auto pc = pmd::controller::plc_config_from_json(doc.contains("plc") ? doc["plc"] : nlohmann::json::object(), "plc");
    if (!pc.ok()) {
      std::fprintf(stderr, "pmdd: %s\n", pc.error().message().c_str());
      return 2;
    }
    auto server = pmd::controller::PlcServer::start(**controller, *pc);
    if (!server.ok()) {
      pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->error("{}", server.error().message());
      return 1;
    }
    plc = std::move(*server);
    pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->info("PLC Modbus TCP server on {}:{}", pc->address, plc->port());
  }
  // The gRPC API (protocol/SPEC.md): <state-dir>/pmdd.sock and
  // 127.0.0.1:50051 by default (TLS beyond loopback), off with "api": false.
  std::unique_ptr<pmd::api::ApiServer> api;
  const bool api_off = doc.contains("api") && doc["api"].is_boolean() && !doc["api"].get<bool>();
  if (!api_off) {
    auto ac = pmd::api::api_config_from_json(doc.contains("api") ? doc["api"] : nlohmann::json::object(), "api", config->state_dir);
    if (!ac.ok()) {
      std::fprintf(stderr, "pmdd: %s\n", ac.error().message().c_str());
      return 2;
    }
    ac->document = doc;
    if (!config_file.empty()) ac->config_file = std::filesystem::absolute(config_file);
    ac->plc = plc.get();
    auto server = pmd::api::ApiServer::start(**controller, *ac);
    if (!server.ok()) {
      pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->error("{}", server.error().message());
      return 1;
    }
    api = std::move(*server);
    if (!api->unix_socket().empty()) pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->info("API on unix:{}", api->unix_socket().string());
    if (!ac->tcp.empty())
      pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->info("API on {} (port {}{})", ac->tcp, api->tcp_port(), ac->tls.enabled ? ", TLS" : "");
  }
  pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->info("pmdd ready: state in {}", config->state_dir.string());
  sd_notify(0, "READY=1");

  // The watchdog is fed while the controller's state can be read, i.e.
  // while its lock is not stuck. It stops before the controller goes: a
  // status() on a destroyed controller was a crash at every SIGTERM under
  // systemd (tests/python/test_systemd.py).
  std::mutex watchdog_mu;
  std::condition_variable watchdog_cv;
  bool running = true;
  std::thread watchdog;
  std::uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0 && usec > 0) {
    watchdog = std::thread([&] {
      std::unique_lock lock(watchdog_mu);
      while (running) {
        lock.unlock();
        (void)(*controller)->status();
        sd_notify(0, "WATCHDOG=1");
        lock.lock();
        watchdog_cv.wait_for(lock, std::chrono::microseconds(usec / 3), [&] { return !running; });
      }
    });
  }
  int sig = 0;
  while (sigwait(&stop, &sig) == 0 && sig == SIGUSR2) (*controller)->wedge_for_test();
  pmd::controller::log_of(pmd::controller::LogComponent::kDaemon)->info("pmdd: {} received, stopping", sig == SIGTERM ? "SIGTERM" : "SIGINT");
  sd_notify(0, "STOPPING=1");
  {
    std::lock_guard lock(watchdog_mu);
    running = false;
  }
  watchdog_cv.notify_all();
  if (watchdog.joinable()) watchdog.join();
  api.reset();
  plc.reset();
  (*controller)->shutdown();
  controller->reset();  // joins the sequencer and worker, applies the safe state
  return 0;
}
