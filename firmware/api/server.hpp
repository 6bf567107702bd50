// pmdd's gRPC service (protocol/SPEC.md): the pmd.v1
// services on the controller's in-process API, on a Unix socket and on
// loopback TCP, with server reflection, explicit message limits, keepalive
// and the tokens of access.hpp.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "api/access.hpp"
#include "api/tls.hpp"
#include "controller/controller.hpp"
#include "controller/plc_server.hpp"
#include "base/status.hpp"

namespace pmd::api {

// The config file's "api" part (docs/config.md).
struct ApiConfig {
  // Empty: none. Default <state-dir>/pmdd.sock.
  std::filesystem::path unix_socket;
  // "host:port"; empty: no TCP. Default 127.0.0.1:50051. Port 0: any free
  // port (ApiServer::tcp_port says which).
  std::string tcp = "127.0.0.1:50051";
  // TLS on the TCP listener (never on the Unix socket, whose file mode is
  // its access control): on by default beyond loopback, where it cannot be
  // turned off (tokens would cross the network in clear); off by default on
  // loopback.
  TlsConfig tls;
  // Default <state-dir>/tokens and <state-dir>/audit.log.
  std::filesystem::path tokens_file, audit_log;
  // The tool's name in GetInfo.
  std::string tool_id = "pmd-sim";
  // Slowing down of refused calls (not in the config file: the tests
  // alone change it).
  FailurePolicy failures;
  // The whole config file as pmdd read it, for Config.Get ({} when none),
  // and where it is, for Config.Set (empty: pmdd runs without one).
  nlohmann::json document = nlohmann::json::object();
  std::filesystem::path config_file;
  // The PLC's server when pmdd runs one (not owned): Config.Set changes
  // its live fields (controller::PlcServer::apply_live).
  controller::PlcServer* plc = nullptr;
};

// Reads "api" (every key optional; unknown keys refused by name). The
// defaults that depend on the state directory are filled from it.
Expected<ApiConfig> api_config_from_json(const nlohmann::json& j, const std::string& path, const std::filesystem::path& state_dir);

// The whole config document checked as pmdd reads it at start, as far as
// that is possible without opening the devices: every key of the
// controller, the API and the PLC, and of "hardware" each section's
// backend name and the camera settings (a backend's own fields are read
// when it opens). Comments ("//" keys) are allowed anywhere. Errors name
// the JSON path under `path`.
Status check_config_document(const nlohmann::json& doc, const std::string& path, const std::filesystem::path& state_dir);

class ApiServer {
 public:
  // Binds and serves; returns once the listeners are up. Refused, by field:
  // a socket path that exists and is not a socket, a port in use, a bad
  // tokens file, a bad TLS certificate or key (tls.hpp).
  static Expected<std::unique_ptr<ApiServer>> start(controller::Controller& controller, const ApiConfig& config);
  ~ApiServer();  // stops accepting, ends every stream (UNAVAILABLE), waits up to 2 s for calls in flight
  ApiServer(const ApiServer&) = delete;
  ApiServer& operator=(const ApiServer&) = delete;

  int tcp_port() const;
  const std::filesystem::path& unix_socket() const;
  // The TCP listener's certificate fingerprint ("AB:CD:..", tls.hpp); empty
  // without TLS.
  const std::string& tls_fingerprint() const;

  struct Impl;

 private:
  explicit ApiServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace pmd::api
