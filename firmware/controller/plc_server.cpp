#include "controller/plc_server.hpp"

#include <arpa/inet.h>
#include <modbus.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <system_error>

#include <nlohmann/json.hpp>
#include "controller/daemon_log.hpp"

#include "base/status.hpp"  // errno_text
#include "hal/config.hpp"
#include "json/json_fields.hpp"

namespace pmd::controller {
namespace {

// The function codes whose frame length libmodbus (3.1) works out itself.
bool libmodbus_frames(std::uint8_t function) {
  switch (function) {
    case 0x01: case 0x02: case 0x03: case 0x04: case 0x05: case 0x06: case 0x07:
    case 0x0F: case 0x10: case 0x11: case 0x16: case 0x17: return true;
    default: return false;
  }
}

// Reads and drops `n` bytes of `fd` within half a second; false if they do not come.
bool drain(int fd, std::size_t n) {
  unsigned char buf[256];
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
  while (n > 0) {
    pollfd p{fd, POLLIN, 0};
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now()).count();
    if (left <= 0 || ::poll(&p, 1, static_cast<int>(left)) <= 0) return false;
    const ssize_t got = ::read(fd, buf, std::min(n, sizeof buf));
    if (got <= 0) return false;
    n -= static_cast<std::size_t>(got);
  }
  return true;
}

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

std::uint16_t state_register(State s) {
  switch (s) {
    case State::kIdle:
    case State::kReady: return 0;
    case State::kLoading: return 1;
    case State::kCapturing: return 2;
    case State::kProcessing: return 3;
    case State::kDone: return 4;
    case State::kError: return 5;
    case State::kAborting: return 6;
  }
  return 0;
}

// Text from registers, two characters each, high byte first, ending at
// the first NUL.
std::string text_of(const std::vector<std::uint16_t>& hr, int first, int count) {
  std::string s;
  for (int i = 0; i < count; ++i) {
    const std::uint16_t r = hr[static_cast<std::size_t>(first + i)];
    for (char c : {static_cast<char>(r >> 8), static_cast<char>(r & 0xff)}) {
      if (c == '\0') return s;
      s.push_back(c);
    }
  }
  return s;
}

}  // namespace

Expected<PlcConfig> plc_config_from_json(const nlohmann::json& j, const std::string& path) {
  PMD_TRY(jf::check_known_fields(j, path, {"address", "port", "unit_id", "word_order", "recipes", "allowlist", "indication_timeout_ms",
                                            "done_timeout_ms", "max_connections"}));
  PlcConfig c;
  PMD_TRY_ASSIGN(c.address, jf::string_or(j, "address", path, c.address));
  PMD_TRY_ASSIGN(c.port, jf::integer_or(j, "port", path, c.port));
  if (c.port < 0 || c.port > 65535) return invalid(jf::join(path, "port"), "must be 0 .. 65535");
  PMD_TRY_ASSIGN(c.unit_id, jf::integer_or(j, "unit_id", path, c.unit_id));
  if (c.unit_id < 1 || c.unit_id > 247) return invalid(jf::join(path, "unit_id"), "must be 1 .. 247");
  PMD_TRY_ASSIGN(const std::string order, jf::string_or(j, "word_order", path, "ABCD"));
  if (order != "ABCD" && order != "CDAB") return invalid(jf::join(path, "word_order"), "must be ABCD or CDAB");
  c.word_order_cdab = order == "CDAB";
  if (const auto* r = jf::optional_member(j, "recipes")) {
    if (!r->is_object()) return invalid(jf::join(path, "recipes"), "must map recipe numbers (\"1\") to recipe names");
    c.recipes.clear();
    for (const auto& [k, v] : r->items()) {
      const std::string f = jf::join(jf::join(path, "recipes"), k);
      char* end = nullptr;
      const long n = std::strtol(k.c_str(), &end, 10);
      if (k.empty() || *end != '\0' || n < 0 || n > 65535) return invalid(f, "the key must be a recipe number 0 .. 65535");
      if (!v.is_string()) return invalid(f, "must be a recipe name");
      c.recipes[static_cast<int>(n)] = v.get<std::string>();
    }
  }
  if (const auto* a = jf::optional_member(j, "allowlist")) {
    if (!a->is_array()) return invalid(jf::join(path, "allowlist"), "must be an array of IPv4 addresses");
    for (const auto& e : *a) {
      in_addr tmp{};
      if (!e.is_string() || inet_pton(AF_INET, e.get<std::string>().c_str(), &tmp) != 1)
        return invalid(jf::join(path, "allowlist"), "must be an array of IPv4 addresses");
      c.allowlist.push_back(e.get<std::string>());
    }
  }
  PMD_TRY_ASSIGN(const int it, jf::integer_or(j, "indication_timeout_ms", path, static_cast<int>(c.indication_timeout.count())));
  if (it < 10 || it > 60000) return invalid(jf::join(path, "indication_timeout_ms"), "must be 10 .. 60000");
  c.indication_timeout = std::chrono::milliseconds(it);
  PMD_TRY_ASSIGN(const int dt, jf::integer_or(j, "done_timeout_ms", path, static_cast<int>(c.done_timeout.count())));
  if (dt < 100 || dt > 3600000) return invalid(jf::join(path, "done_timeout_ms"), "must be 100 .. 3600000");
  c.done_timeout = std::chrono::milliseconds(dt);
  PMD_TRY_ASSIGN(c.max_connections, jf::integer_or(j, "max_connections", path, c.max_connections));
  if (c.max_connections < 1 || c.max_connections > 64) return invalid(jf::join(path, "max_connections"), "must be 1 .. 64");
  return c;
}

Expected<std::unique_ptr<PlcServer>> PlcServer::start(Controller& controller, const PlcConfig& config) {
  std::unique_ptr<PlcServer> s(new PlcServer(controller, config));
  s->coils_.assign(plc::kCoils, 0);
  s->dis_.assign(plc::kDis, 0);
  s->hrs_.assign(plc::kHrs, 0);
  s->irs_.assign(plc::kIrs, 0);
  const std::string where = "plc " + config.address + ":" + std::to_string(config.port);
  s->listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (s->listen_fd_ < 0) return Error{ErrorCode::kIo, where, "socket: " + errno_text(errno)};
  const int one = 1;
  ::setsockopt(s->listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(config.port));
  if (inet_pton(AF_INET, config.address.c_str(), &a.sin_addr) != 1) return invalid(where, "address is not an IPv4 address");
  if (::bind(s->listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    const int err = errno;
    return Error{ErrorCode::kIo, where,
                 "cannot listen: " + errno_text(err) + (err == EACCES ? " (ports below 1024 need CAP_NET_BIND_SERVICE)" : "")};
  }
  if (::listen(s->listen_fd_, 16) != 0) return Error{ErrorCode::kIo, where, "listen: " + errno_text(errno)};
  socklen_t len = sizeof a;
  ::getsockname(s->listen_fd_, reinterpret_cast<sockaddr*>(&a), &len);
  s->port_ = ntohs(a.sin_port);
  s->indication_ms_ = config.indication_timeout.count();
  s->last_beat_ = Clock::now();
  s->tick();  // the first image before anyone can read it
  s->acceptor_ = std::thread([p = s.get()] { p->accept_loop(); });
  s->ticker_ = std::thread([p = s.get()] { p->tick_loop(); });
  return s;
}

PlcServer::~PlcServer() {
  stopping_ = true;
  if (acceptor_.joinable()) acceptor_.join();
  if (ticker_.joinable()) ticker_.join();
  std::vector<std::thread> conns;
  {
    std::lock_guard lock(threads_mu_);
    conns.swap(connections_);
  }
  for (auto& t : conns)
    if (t.joinable()) t.join();
  if (listen_fd_ >= 0) ::close(listen_fd_);
}

bool PlcServer::changes_while_serving(const std::string& key) {
  return key == "allowlist" || key == "indication_timeout_ms" || key == "done_timeout_ms" || key == "recipes" || key == "max_connections";
}

void PlcServer::apply_live(const PlcConfig& next) {
  {
    std::lock_guard lock(mu_);
    cfg_.recipes = next.recipes;
    cfg_.done_timeout = next.done_timeout;
  }
  indication_ms_ = next.indication_timeout.count();
  std::lock_guard lock(threads_mu_);
  cfg_.max_connections = next.max_connections;
  cfg_.allowlist = next.allowlist;
  for (const auto& c : open_) {
    if (c->reaped || allowed(c->peer)) continue;
    c->reaped = true;
    ::shutdown(c->fd, SHUT_RDWR);  // its thread sees the end and closes it
    log_of(LogComponent::kPlc)->warn("PLC: connection from {} closed: no longer on the allowlist", c->peer);
  }
}

// Called with threads_mu_ held.
bool PlcServer::allowed(const std::string& ip) const {
  return cfg_.allowlist.empty() || std::find(cfg_.allowlist.begin(), cfg_.allowlist.end(), ip) != cfg_.allowlist.end();
}

void PlcServer::accept_loop() {
  while (!stopping_) {
    pollfd p{listen_fd_, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    sockaddr_in peer{};
    socklen_t len = sizeof peer;
    const int fd = ::accept4(listen_fd_, reinterpret_cast<sockaddr*>(&peer), &len, SOCK_CLOEXEC);
    if (fd < 0) continue;
    char ip[INET_ADDRSTRLEN] = {0};
    inet_ntop(AF_INET, &peer.sin_addr, ip, sizeof ip);
    bool full, ok;
    {
      std::lock_guard lock(threads_mu_);
      ok = allowed(ip);
      full = static_cast<int>(open_.size()) >= cfg_.max_connections;
    }
    if (!ok || (full && !make_room())) {
      if (!ok) log_of(LogComponent::kPlc)->warn("PLC: connection from {} refused: not on the allowlist", ip);
      ::close(fd);  // refused before a byte is read
      continue;
    }
    auto c = std::make_shared<Connection>();
    c->fd = fd;
    c->peer = ip;
    c->last_request_ns = std::chrono::steady_clock::now().time_since_epoch().count();
    std::lock_guard lock(threads_mu_);
    open_.push_back(c);
    try {
      connections_.emplace_back([this, c] { serve(c); });
    } catch (const std::system_error& ex) {
      // No thread for it (EAGAIN: memory ran out): the PLC is refused and
      // tries again; an exception here would end pmdd.
      open_.pop_back();
      ::close(fd);
      log_of(LogComponent::kPlc)->error("PLC: connection from {} refused: no thread to serve it ({})", ip, ex.what());
    }
  }
}

// Every slot is taken: the connection idle for longest (a PLC's old
// connection after a cable pull or a restart, which its peer will never
// use again) is closed so that the new one is served. False when there is
// none to close.
bool PlcServer::make_room() {
  std::lock_guard lock(threads_mu_);
  std::shared_ptr<Connection> oldest;
  for (const auto& c : open_)
    if (!c->reaped && (!oldest || c->last_request_ns < oldest->last_request_ns)) oldest = c;
  if (!oldest) return false;
  oldest->reaped = true;
  ::shutdown(oldest->fd, SHUT_RDWR);  // its thread sees the end and closes it
  log_of(LogComponent::kPlc)->info("PLC: every connection slot ({}) taken: closed the one idle longest, from {}", cfg_.max_connections, oldest->peer);
  return true;
}

void PlcServer::forget(const std::shared_ptr<Connection>& conn) {
  std::lock_guard lock(threads_mu_);
  open_.erase(std::remove(open_.begin(), open_.end(), conn), open_.end());
}

void PlcServer::serve(std::shared_ptr<Connection> conn) {
  const int fd = conn->fd;
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", port_);
  modbus_mapping_t* map = modbus_mapping_new(plc::kCoils, plc::kDis, plc::kHrs, plc::kIrs);
  if (ctx == nullptr || map == nullptr) {
    forget(conn);
    ::close(fd);
    if (ctx != nullptr) modbus_free(ctx);
    if (map != nullptr) modbus_mapping_free(map);
    return;
  }
  modbus_set_socket(ctx, fd);
  std::int64_t timeout_ms = 0;
  std::vector<std::uint8_t> req(MODBUS_TCP_MAX_ADU_LENGTH);
  while (!stopping_) {
    // Once a request starts it must be complete within the indication
    // timeout (Config.Set may change it: taken before each request).
    if (const std::int64_t ms = indication_ms_; ms != timeout_ms) {
      timeout_ms = ms;
      const auto sec = static_cast<std::uint32_t>(ms / 1000), usec = static_cast<std::uint32_t>(ms % 1000 * 1000);
      modbus_set_indication_timeout(ctx, sec, usec);
      modbus_set_byte_timeout(ctx, sec, usec);
    }
    pollfd p{fd, POLLIN, 0};
    const int r = ::poll(&p, 1, 100);
    if (r == 0) continue;
    if (r < 0 || (p.revents & (POLLERR | POLLHUP)) != 0) break;
    const int n = modbus_receive(ctx, req.data());
    if (n < 0) break;   // closed, broken, or a frame not completed in time
    if (n == 0) continue;  // not for us (libmodbus filtered it)
    // libmodbus frames a request by its function code and leaves the MBAP
    // header's length and protocol id unchecked; a header that disagrees
    // with the frame means the stream's framing is lost (what follows
    // would be read from the middle of a frame), so the connection ends.
    const int mbap_length = req[4] << 8 | req[5];
    if (req[2] != 0 || req[3] != 0) break;
    if (mbap_length != n - 6) {
      // One exception: a function libmodbus does not know it frames by the
      // code alone; the body the header announces is read and dropped, and
      // the answer is the illegal-function exception.
      if (mbap_length > n - 6 && mbap_length <= 254 && !libmodbus_frames(req[7]) &&
          drain(modbus_get_socket(ctx), static_cast<std::size_t>(mbap_length - (n - 6)))) {
        modbus_reply_exception(ctx, req.data(), MODBUS_EXCEPTION_ILLEGAL_FUNCTION);
        continue;
      }
      break;
    }
    const int header = modbus_get_header_length(ctx);
    if (req[static_cast<std::size_t>(header - 1)] != cfg_.unit_id) {
      modbus_reply_exception(ctx, req.data(), MODBUS_EXCEPTION_GATEWAY_TARGET);
      continue;
    }
    std::lock_guard lock(mu_);
    std::copy(coils_.begin(), coils_.end(), map->tab_bits);
    std::copy(dis_.begin(), dis_.end(), map->tab_input_bits);
    std::copy(hrs_.begin(), hrs_.end(), map->tab_registers);
    std::copy(irs_.begin(), irs_.end(), map->tab_input_registers);
    // The mapping is exactly the register map: any address beyond it, and
    // any write to inputs (no function code does that), is answered with
    // the illegal-address exception by libmodbus itself.
    if (modbus_reply(ctx, req.data(), n, map) < 0) break;
    std::copy(map->tab_bits, map->tab_bits + plc::kCoils, coils_.begin());
    std::copy(map->tab_registers, map->tab_registers + plc::kHrs, hrs_.begin());
    conn->last_request_ns = std::chrono::steady_clock::now().time_since_epoch().count();
  }
  forget(conn);
  modbus_close(ctx);
  modbus_free(ctx);
  modbus_mapping_free(map);
}

void PlcServer::tick_loop() {
  while (!stopping_) {
    std::this_thread::sleep_for(20ms);
    tick();
  }
}

void PlcServer::put_float(int reg, double v) {
  const float f = static_cast<float>(v);
  std::uint32_t bits = 0;
  std::memcpy(&bits, &f, sizeof bits);
  const auto hi = static_cast<std::uint16_t>(bits >> 16), lo = static_cast<std::uint16_t>(bits & 0xffff);
  irs_[static_cast<std::size_t>(reg)] = cfg_.word_order_cdab ? lo : hi;
  irs_[static_cast<std::size_t>(reg + 1)] = cfg_.word_order_cdab ? hi : lo;
}

void PlcServer::publish_result(const MeasurementRecord& r) {
  const double nan = std::nan("");
  const bool gated = r.error_code == code(Fault::kQualityGate) || r.error_code == code(Fault::kPreQualityFailed);
  put_float(plc::kIrStressMean, r.stress_mean_mpa.value_or(nan));
  put_float(plc::kIrSigmaX, r.stress_x_center_mpa.value_or(nan));
  put_float(plc::kIrSigmaY, r.stress_y_center_mpa.value_or(nan));
  put_float(plc::kIrBow, r.bow_um.value_or(nan));
  put_float(plc::kIrWarp, r.warp_um.value_or(nan));
  put_float(plc::kIrRadius, r.radius_m.value_or(nan));
  irs_[plc::kIrJudgement] = r.judgement == Judgement::kPass ? 1 : (r.judgement == Judgement::kFail || gated) ? 2 : 0;
  irs_[plc::kIrMeasurementId] = static_cast<std::uint16_t>(static_cast<std::uint64_t>(r.id) >> 16);
  irs_[plc::kIrMeasurementId + 1] = static_cast<std::uint16_t>(static_cast<std::uint64_t>(r.id) & 0xffff);
}

void PlcServer::latch_and_start() {
  // Called with mu_ held: the parameters as the PLC wrote them when START rose.
  StartRequest req;
  req.wafer_id = text_of(hrs_, plc::kHrWaferId, 16);
  req.lot = text_of(hrs_, plc::kHrLot, 8);
  req.slot = hrs_[plc::kHrSlot];
  const int kind = hrs_[plc::kHrKind];
  const int recipe_no = hrs_[plc::kHrRecipe];
  auto fail_start = [&](Fault f) {
    error_code_ = code(f);
    phase_ = Phase::kError;
  };
  if (kind > 2) return fail_start(Fault::kKindInvalid);
  req.kind = kind == 0 ? MeasurementKind::kSingle : kind == 1 ? MeasurementKind::kPre : MeasurementKind::kPost;
  const auto it = cfg_.recipes.find(recipe_no);
  if (it == cfg_.recipes.end()) return fail_start(Fault::kRecipeNotFound);
  req.recipe = it->second;
  const StartOutcome out = controller_.start(req);
  if (!out.ok()) return fail_start(out.error->fault);
  running_id_ = out.id;
  error_code_ = 0;
  phase_ = Phase::kBusy;
}

// The PLC's running measurement once it has ended, with the status read
// after it: the store says done a moment before the controller has counted
// the result and left processing. Until the status shows it, the
// measurement stays BUSY here, so that DONE never comes with a state
// register that still says processing.
std::optional<MeasurementRecord> PlcServer::finished(ToolStatus* status) {
  std::int64_t running = 0;
  {
    std::lock_guard lock(mu_);
    running = phase_ == Phase::kBusy ? running_id_ : 0;
  }
  std::optional<MeasurementRecord> ended;
  if (running != 0) {
    auto r = controller_.store().get(running);
    if (r.ok() && r->state != RecordState::kRunning) ended = *r;
  }
  *status = controller_.status();
  if (ended && ended->state == RecordState::kDone && status->last_result_id < static_cast<std::uint64_t>(ended->id)) ended.reset();
  return ended;
}

void PlcServer::tick() {
  ToolStatus st;
  const std::optional<MeasurementRecord> finished = this->finished(&st);
  bool wafer = false;
  if (controller_.devices().stage) {
    auto w = controller_.devices().stage->input("wafer_present");
    wafer = w.ok() && *w;
  }
  std::lock_guard lock(mu_);
  const auto now = Clock::now();
  while (now - last_beat_ >= 1s) {
    ++heartbeat_;
    last_beat_ += 1s;
  }
  const bool start = coils_[plc::kCoilStart] != 0, abort = coils_[plc::kCoilAbort] != 0, reset = coils_[plc::kCoilResetError] != 0;
  if (abort && !abort_seen_) (void)controller_.abort();
  if (reset && !reset_seen_ && phase_ == Phase::kError) {
    (void)controller_.reset_error();
    error_code_ = 0;
    phase_ = Phase::kReady;
  }
  const bool tool_ready = st.state == State::kReady || st.state == State::kDone || st.state == State::kIdle;
  if (start && !start_seen_) {
    if (phase_ == Phase::kReady && tool_ready) latch_and_start();
    else error_code_ = code(Fault::kStartWhileNotReady);  // ignored, and said so
  }
  if (finished && phase_ == Phase::kBusy && finished->id == running_id_) {
    if (finished->state == RecordState::kDone) {
      // Results first, then the counter, then DONE: a PLC that sees DONE
      // reads results that are already durable in the store.
      publish_result(*finished);
      ++counter_;
      phase_ = Phase::kDone;
      done_at_ = now;
    } else {
      // No result: the result registers hold this measurement's id and NaN,
      // never the previous wafer's numbers; a failed quality gate is judged
      // fail (docs/plc-register-map.md).
      publish_result(*finished);
      error_code_ = static_cast<std::uint16_t>(finished->error_code);
      phase_ = Phase::kError;
    }
  }
  if (phase_ == Phase::kDone) {
    if (!start) {
      phase_ = Phase::kReady;
    } else if (now - done_at_ > cfg_.done_timeout) {
      phase_ = Phase::kReady;
      error_code_ = code(Fault::kHandshakeTimeout);
    }
  }
  start_seen_ = start;
  abort_seen_ = abort;
  reset_seen_ = reset;
  dis_[plc::kDiReady] = phase_ == Phase::kReady && tool_ready;
  dis_[plc::kDiBusy] = phase_ == Phase::kBusy;
  dis_[plc::kDiDone] = phase_ == Phase::kDone;
  dis_[plc::kDiError] = phase_ == Phase::kError;
  dis_[plc::kDiWaferPresent] = wafer;
  dis_[plc::kDiCalibrationValid] = st.calibration_valid;  // low once the active calibration is stale
  irs_[plc::kIrState] = phase_ == Phase::kError ? 5 : state_register(st.state);
  irs_[plc::kIrError] = error_code_;
  irs_[plc::kIrCounter] = counter_;
  irs_[plc::kIrProgress] = static_cast<std::uint16_t>(std::clamp(st.progress_percent, 0.0, 100.0));
  irs_[plc::kIrHeartbeat] = heartbeat_;
  put_float(plc::kIrTestValue, 123.45);
}

}  // namespace pmd::controller
