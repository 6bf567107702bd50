// The PLC's interface to pmdd: a Modbus TCP server (libmodbus) whose
// register map is a contract (docs/plc-register-map.md), on the same
// in-process Controller API as the gRPC service. One thread per PLC
// connection (a half-sent frame stalls only its own connection, for at
// most the indication timeout), one thread for the handshake and the
// heartbeat.
#pragma once

#include <atomic>
#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "controller/controller.hpp"
#include "pmd/protocol/plc_registers.hpp"

namespace pmd::controller {

struct PlcConfig {
  std::string address = "127.0.0.1";  // 0.0.0.0 to serve the tool's network
  int port = 1502;                    // 502 needs CAP_NET_BIND_SERVICE (docs/plc-register-map.md)
  int unit_id = 1;
  bool word_order_cdab = false;       // floats: ABCD (high word first) unless set
  std::map<int, std::string> recipes{{1, "sim-300"}};  // recipe number -> recipe name
  std::vector<std::string> allowlist;  // client IPv4 addresses; empty: any
  std::chrono::milliseconds indication_timeout{1000};  // a frame must complete within this
  std::chrono::milliseconds done_timeout{30000};       // START not cleared after DONE: back to READY
  int max_connections = 8;
};

Expected<PlcConfig> plc_config_from_json(const nlohmann::json& j, const std::string& path);


class PlcServer {
 public:
  // Binds and starts serving. Errors: the address or port (kIo, naming it).
  static Expected<std::unique_ptr<PlcServer>> start(Controller& controller, const PlcConfig& config);
  ~PlcServer();  // stops, closes every connection
  int port() const { return port_; }

  // The fields of `next` that change while it serves (Config.Set,
  // docs/config.md "Changing it through the API"): the allowlist (a
  // connection from an address no longer on it is closed at once), the
  // indication timeout (from each connection's next request on), the done
  // timeout, the recipe numbers and the connection limit (new connections).
  // Address, port, unit id and word order are read at start only.
  static bool changes_while_serving(const std::string& key);
  void apply_live(const PlcConfig& next);

 private:
  PlcServer(Controller& c, PlcConfig cfg) : controller_(c), cfg_(std::move(cfg)) {}
  // One PLC connection: its socket, and when it last sent a whole request
  // (the oldest idle one makes room when every slot is taken).
  struct Connection {
    int fd = -1;
    std::string peer;
    std::atomic<std::int64_t> last_request_ns{0};
    std::atomic<bool> reaped{false};
  };
  void accept_loop();
  bool make_room();
  bool allowed(const std::string& ip) const;
  void forget(const std::shared_ptr<Connection>& conn);
  void serve(std::shared_ptr<Connection> c);
  void tick_loop();
  void tick();
  std::optional<MeasurementRecord> finished(ToolStatus* status);
  void latch_and_start();
  void publish_result(const MeasurementRecord& r);
  void put_float(int reg, double v);

  Controller& controller_;
  // The config: address, port, unit_id and word order fixed at start;
  // allowlist and max_connections guarded by threads_mu_, recipes and
  // done_timeout by mu_; the indication timeout in indication_ms_.
  PlcConfig cfg_;
  std::atomic<std::int64_t> indication_ms_{1000};
  int port_ = 0;
  int listen_fd_ = -1;
  std::atomic<bool> stopping_{false};
  std::thread acceptor_, ticker_;
  std::mutex threads_mu_;
  std::vector<std::thread> connections_;
  std::vector<std::shared_ptr<Connection>> open_;  // guarded by threads_mu_; a connection leaves it as its thread ends

  // The register image, guarded by mu_ (the connections read and write it,
  // the ticker reads the PLC's writes and publishes the tool's state).
  std::mutex mu_;
  std::vector<std::uint8_t> coils_, dis_;
  std::vector<std::uint16_t> hrs_, irs_;
  // Handshake.
  enum class Phase { kReady, kBusy, kDone, kError } phase_ = Phase::kReady;
  bool start_seen_ = false, abort_seen_ = false, reset_seen_ = false;
  std::int64_t running_id_ = 0;
  std::chrono::steady_clock::time_point done_at_{};
  std::uint16_t error_code_ = 0;
  std::uint16_t counter_ = 0, heartbeat_ = 0;
  std::chrono::steady_clock::time_point last_beat_{};
};

}  // namespace pmd::controller
