#include <cerrno>
#include <chrono>
#include <cstring>
#include <mutex>
#include <thread>

#include <modbus.h>
#include <nlohmann/json.hpp>

#include "hal/config.hpp"
#include "hal/modbus/backend.hpp"
#include "hal/stage_config.hpp"
#include "json/json_fields.hpp"

namespace pmd::hal::modbus {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

struct Options {
  std::string host = "127.0.0.1";
  int port = 502;
  int unit_id = 1;
  milliseconds timeout{200};        // per request, and for the TCP connect
  milliseconds poll{10};            // input polling for debounce and waits
  milliseconds reconnect_max{2000};  // the longest pause between reconnect attempts
  IoMap map;
};

std::string modbus_text(int err) { return modbus_strerror(err); }

// An exception response from the module (it answered, and refused).
bool is_exception(int err) { return err > MODBUS_ENOBASE && err < MODBUS_ENOBASE + 20; }

class ModbusStage final : public StageIo {
 public:
  explicit ModbusStage(Options o) : o_(std::move(o)), name_("stage modbus " + o_.host + ":" + std::to_string(o_.port)) {}
  ~ModbusStage() override {
    (void)safe_state();
    std::lock_guard lock(mu_);
    close_locked();
  }

  Status connect() {
    std::lock_guard lock(mu_);
    return connect_locked();
  }

  std::vector<std::string> output_names() const override { return names(o_.map.outputs); }
  std::vector<std::string> input_names() const override { return names(o_.map.inputs); }

  Status set_output(std::string_view name, bool active) override {
    const IoLine* l = o_.map.output(name);
    if (l == nullptr) return unknown("output", name);
    const Status s = write_coil(*l, active);
    if (!s.ok()) (void)safe_state();
    return s;
  }

  Expected<bool> output(std::string_view name) override {
    const IoLine* l = o_.map.output(name);
    if (l == nullptr) return unknown("output", name);
    return read_bit(*l, false);
  }

  Expected<bool> input(std::string_view name) override {
    const IoLine* l = o_.map.input(name);
    if (l == nullptr) return unknown("input", name);
    return debounced_level([this, l] { return read_bit(*l, true); }, l->debounce, o_.poll,
                           Clock::now() + l->debounce * 4 + o_.timeout * 4, field(*l));
  }

  Status wait_input(std::string_view name, bool level, milliseconds timeout) override {
    const IoLine* l = o_.map.input(name);
    if (l == nullptr) return unknown("input", name);
    return wait_level([this, l] { return read_bit(*l, true); }, level, l->debounce, o_.poll, timeout, field(*l));
  }

  Status safe_state() override {
    Status first;
    for (const IoLine& l : o_.map.outputs) {
      const Status s = write_coil(l, l.safe);
      if (first.ok() && !s.ok()) first = s;
    }
    return first;
  }

 private:
  static std::vector<std::string> names(const std::vector<IoLine>& lines) {
    std::vector<std::string> out;
    for (const auto& l : lines) out.push_back(l.name);
    return out;
  }
  Error unknown(const char* kind, std::string_view name) const {
    return Error{ErrorCode::kNotFound, name_, std::string("no ") + kind + " named \"" + std::string(name) + "\" in the config"};
  }
  std::string field(const IoLine& l) const { return name_ + ": " + l.name + " (" + (o_.map.input(l.name) ? "discrete input " : "coil ") + l.line_text() + ")"; }

  void close_locked() {
    if (ctx_ != nullptr) {
      modbus_close(ctx_);
      modbus_free(ctx_);
      ctx_ = nullptr;
    }
  }

  // Connects unless connected. After a failure the next attempt waits for a
  // backoff that doubles up to reconnect_max; until then calls fail at once
  // (a sequencer polling a dead module must not hammer it, nor stall).
  Status connect_locked() {
    if (ctx_ != nullptr) return Status::Ok();
    const auto now = Clock::now();
    if (now < next_attempt_)
      return Error{ErrorCode::kIo, name_, "not connected (last error: " + last_error_ + "); next attempt in " +
                                             std::to_string(std::chrono::duration_cast<milliseconds>(next_attempt_ - now).count()) + " ms"};
    ctx_ = modbus_new_tcp(o_.host.c_str(), o_.port);
    if (ctx_ == nullptr) return Error{ErrorCode::kInvalidArgument, name_, "cannot create a Modbus TCP context: " + modbus_text(errno)};
    modbus_set_slave(ctx_, o_.unit_id);
    const auto us = std::chrono::duration_cast<std::chrono::microseconds>(o_.timeout).count();
    modbus_set_response_timeout(ctx_, static_cast<std::uint32_t>(us / 1000000), static_cast<std::uint32_t>(us % 1000000));
    // A frame started but not finished: wait no longer than the timeout between bytes.
    modbus_set_byte_timeout(ctx_, static_cast<std::uint32_t>(us / 1000000), static_cast<std::uint32_t>(us % 1000000));
    if (modbus_connect(ctx_) != 0) {
      const int err = errno;
      close_locked();
      failed(modbus_text(err));
      return Error{err == ECONNREFUSED ? ErrorCode::kIo : (err == ETIMEDOUT || err == EINPROGRESS ? ErrorCode::kTimeout : ErrorCode::kIo), name_,
                   "cannot connect: " + modbus_text(err)};
    }
    backoff_ = milliseconds(0);
    return Status::Ok();
  }

  void failed(std::string why) {
    last_error_ = std::move(why);
    backoff_ = backoff_.count() == 0 ? milliseconds(50) : std::min(backoff_ * 2, o_.reconnect_max);
    next_attempt_ = Clock::now() + backoff_;
  }

  // The error of a request that failed with errno `err`. A module that
  // answered with an exception stays connected; a timeout or a broken
  // connection drops it, since a late answer would otherwise be taken for
  // the reply to the next request.
  Error request_error(int err, const std::string& what) {
    if (is_exception(err)) return Error{ErrorCode::kIo, what, "the module refused: " + modbus_text(err)};
    const bool timeout = err == ETIMEDOUT;
    close_locked();
    failed(modbus_text(err));
    return Error{timeout ? ErrorCode::kTimeout : ErrorCode::kIo, what,
                 timeout ? "no answer within " + std::to_string(o_.timeout.count()) + " ms" : modbus_text(err)};
  }

  Status write_coil(const IoLine& l, bool active) {
    std::lock_guard lock(mu_);
    PMD_TRY(connect_locked());
    const bool level = active != l.active_low;
    if (modbus_write_bit(ctx_, l.line_offset, level ? 1 : 0) != 1) return request_error(errno, field(l));
    return Status::Ok();
  }

  Expected<bool> read_bit(const IoLine& l, bool input) {
    std::lock_guard lock(mu_);
    PMD_TRY(connect_locked());
    std::uint8_t bit = 0;
    const int n = input ? modbus_read_input_bits(ctx_, l.line_offset, 1, &bit) : modbus_read_bits(ctx_, l.line_offset, 1, &bit);
    if (n != 1) return request_error(errno, field(l));
    return (bit != 0) != l.active_low;
  }

  Options o_;
  std::string name_;
  std::mutex mu_;
  modbus_t* ctx_ = nullptr;
  milliseconds backoff_{0};
  Clock::time_point next_attempt_{};
  std::string last_error_;
};

Expected<Options> parse(const nlohmann::json& s, const std::string& path) {
  PMD_TRY(jf::check_known_fields(s, path, {"backend", "host", "port", "unit_id", "timeout_ms", "poll_ms", "reconnect_max_ms", "outputs", "inputs"}));
  Options o;
  PMD_TRY_ASSIGN(o.host, jf::string_or(s, "host", path, o.host));
  PMD_TRY_ASSIGN(o.port, jf::integer_or(s, "port", path, o.port));
  if (o.port < 1 || o.port > 65535) return invalid(jf::join(path, "port"), "must be 1 .. 65535");
  PMD_TRY_ASSIGN(o.unit_id, jf::integer_or(s, "unit_id", path, o.unit_id));
  if (o.unit_id < 0 || o.unit_id > 247) return invalid(jf::join(path, "unit_id"), "must be 0 .. 247");
  auto ms = [&](const char* key, milliseconds& v, int lo, int hi) -> Status {
    PMD_TRY_ASSIGN(const int x, jf::integer_or(s, key, path, static_cast<int>(v.count())));
    if (x < lo || x > hi) return invalid(jf::join(path, key), "must be " + std::to_string(lo) + " .. " + std::to_string(hi) + " ms");
    v = milliseconds(x);
    return Status::Ok();
  };
  PMD_TRY(ms("timeout_ms", o.timeout, 1, 60000));
  PMD_TRY(ms("poll_ms", o.poll, 1, 10000));
  PMD_TRY(ms("reconnect_max_ms", o.reconnect_max, 50, 600000));
  PMD_TRY_ASSIGN(o.map, parse_io_map(s, path, true));
  return o;
}

}  // namespace

void add_backends(Backends& b) {
  b.stages["modbus"] = [](const nlohmann::json& section, const std::string& path, OpenContext&) -> Expected<std::unique_ptr<StageIo>> {
    PMD_TRY_ASSIGN(Options o, parse(section, path));
    auto stage = std::make_unique<ModbusStage>(std::move(o));
    // Refuse at open a module that is not there, and start from the safe state.
    PMD_TRY(stage->connect());
    PMD_TRY(stage->safe_state());
    return std::unique_ptr<StageIo>(std::move(stage));
  };
}

}  // namespace pmd::hal::modbus
