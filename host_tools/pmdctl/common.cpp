#include "pmdctl/common.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <span>
#include <sstream>
#include <string>

#include "pmd/files.hpp"

namespace pmdctl {

namespace fs = std::filesystem;

int exit_code_for(const pmd::RpcError& e) {
  if (e.auth_failed()) return kAuth;
  if (e.connection_lost() || (e.grpc_code == 4 && !e.has_detail && e.message.rfind("cannot connect", 0) == 0)) return kNoConnect;
  if (e.grpc_code == 12) return kUnimplemented;
  return kFailed;
}

// Prints the error for a person (and as JSON on stdout with --json) and
// returns the exit code.
int report(const Globals& g, const pmd::RpcError& e, const std::string& doing) {
  std::string line = e.describe();
  if (e.auth_failed())
    line = e.grpc_code == 16 ? "not authenticated (UNAUTHENTICATED): " + line +
                                   " — check --token-file / --role / --token (pmdd's tokens file is <state-dir>/tokens)"
                             : "permission denied (PERMISSION_DENIED): " + line + " — this needs a token of a higher role (--role)";
  std::cerr << "pmdctl: " << (doing.empty() ? "" : doing + ": ") << line << "\n";
  const int code = exit_code_for(e);
  if (g.json) {
    json j = {{"ok", false},
              {"exit_code", code},
              {"grpc_code", e.code_name()},
              {"message", e.message},
              {"fault_code", e.fault_code},
              {"fault_name", e.fault_name},
              {"field", e.field},
              {"reason", e.reason},
              {"action", e.action}};
    std::cout << j.dump() << "\n";
  }
  return code;
}

int usage_error(const Globals& g, const std::string& message) {
  std::cerr << "pmdctl: " << message << "\n";
  if (g.json) std::cout << json{{"ok", false}, {"exit_code", kUsage}, {"message", message}}.dump() << "\n";
  return kUsage;
}

// The socket's absolute path without "." and ".." steps: a Unix socket's
// path is at most 107 bytes, and a relative path made absolute by prefixing
// the working directory can pass that bound while naming a short path.
static std::string socket_path(const std::string& given) {
  std::error_code ec;
  std::filesystem::path p = std::filesystem::weakly_canonical(std::filesystem::absolute(given, ec), ec);
  if (ec) p = std::filesystem::absolute(given, ec).lexically_normal();
  return p.string();
}

pmd::Result<std::unique_ptr<pmd::Client>> connect(const Globals& g) {
  pmd::ConnectOptions o;
  if (!g.host.empty())
    o.target = g.host;
  else if (!g.socket.empty())  // a path, relative to where pmdctl runs (gRPC would take "unix:a/b" for a host name)
    o.target = g.socket.rfind("unix:", 0) == 0 ? g.socket : "unix:" + socket_path(g.socket);
  o.token = g.token;
  o.tokens_file = g.token_file;
  o.role = g.role;
  o.tls_cert_file = g.tls_cert;
  o.tls_fingerprint = g.tls_fingerprint;
  o.tls_server_name = g.tls_name;
  o.call_timeout = std::chrono::milliseconds(static_cast<long>(g.timeout_s * 1000));
  // Connecting is a call too: a short --timeout also shortens the wait for
  // a daemon that does not answer (or a TLS handshake that fails).
  o.connect_timeout = std::min(o.connect_timeout, o.call_timeout);
  return pmd::Client::connect(o);
}

json optional_number(bool has, double v) { return has ? json(v) : json(nullptr); }

json to_json(const pmd::v1::Measurement& m) {
  return {{"id", m.id()},
          {"wafer_id", m.wafer_id()},
          {"lot", m.lot()},
          {"slot", m.slot()},
          {"kind", pmd::to_string(m.kind())},
          {"recipe_name", m.recipe_name()},
          {"recipe_version", m.recipe_version()},
          {"calibration_id", m.calibration_id()},
          {"state", pmd::to_string(m.state())},
          {"error_code", m.error_code()},
          {"error_name", m.error_name()},
          {"error_message", m.error_message()},
          {"started_unix_ms", m.started_unix_ms()},
          {"finished_unix_ms", m.finished_unix_ms()},
          {"stress_mean_mpa", optional_number(m.has_stress_mean_mpa(), m.stress_mean_mpa())},
          {"stress_x_center_mpa", optional_number(m.has_stress_x_center_mpa(), m.stress_x_center_mpa())},
          {"stress_y_center_mpa", optional_number(m.has_stress_y_center_mpa(), m.stress_y_center_mpa())},
          {"bow_um", optional_number(m.has_bow_um(), m.bow_um())},
          {"warp_um", optional_number(m.has_warp_um(), m.warp_um())},
          {"radius_m", optional_number(m.has_radius_m(), m.radius_m())},
          {"judgement", pmd::to_string(m.judgement())},
          {"pre_id", m.has_pre_id() ? json(m.pre_id()) : json(nullptr)},
          {"reprocessed_from_id", m.has_reprocessed_from_id() ? json(m.reprocessed_from_id()) : json(nullptr)},
          {"bytes", m.bytes()}};
}

json to_json(const pmd::v1::ErrorDetail& d) {
  return {{"code", d.code()}, {"name", d.name()}, {"field", d.field()}, {"reason", d.reason()}, {"action", d.action()}};
}

json grid_json(const pmd::v1::Grid& g) {
  return {{"x0_mm", g.x0_mm()}, {"y0_mm", g.y0_mm()}, {"dx_mm", g.dx_mm()}, {"dy_mm", g.dy_mm()}, {"nx", g.nx()}, {"ny", g.ny()}};
}

std::string time_text(std::int64_t unix_ms) {
  if (unix_ms <= 0) return "-";
  const std::time_t t = static_cast<std::time_t>(unix_ms / 1000);
  std::tm tm{};
  localtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M:%S", &tm);
  return buf;
}

std::string fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

void print_record(const pmd::v1::Measurement& m) {
  std::cout << "measurement " << m.id() << ": " << pmd::to_string(m.state()) << "\n"
            << "  wafer " << m.wafer_id() << (m.lot().empty() ? "" : "  lot " + m.lot()) << "  slot " << m.slot() << "  kind "
            << pmd::to_string(m.kind()) << "\n"
            << "  recipe " << m.recipe_name() << " v" << m.recipe_version() << "  calibration " << m.calibration_id() << "\n"
            << "  started " << time_text(m.started_unix_ms()) << "  finished " << time_text(m.finished_unix_ms()) << "\n";
  if (m.error_code() != 0) std::cout << "  fault " << m.error_code() << " " << m.error_name() << ": " << m.error_message() << "\n";
  if (m.has_stress_mean_mpa())
    std::cout << "  stress mean " << fixed(m.stress_mean_mpa(), 2) << " MPa  centre x " << fixed(m.stress_x_center_mpa(), 2)
              << " MPa  y " << fixed(m.stress_y_center_mpa(), 2) << " MPa\n";
  if (m.has_bow_um())
    std::cout << "  bow " << fixed(m.bow_um(), 3) << " um  warp " << fixed(m.warp_um(), 3) << " um  radius " << fixed(m.radius_m(), 2)
              << " m\n";
  if (m.state() == pmd::v1::MEASUREMENT_STATE_DONE) std::cout << "  judgement " << pmd::to_string(m.judgement()) << "\n";
  if (m.has_pre_id()) std::cout << "  paired with pre " << m.pre_id() << "\n";
  if (m.has_reprocessed_from_id()) std::cout << "  reprocessed from " << m.reprocessed_from_id() << "\n";
}

pmd::Result<std::string> read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  pmd::RpcError e;
  e.grpc_code = 3;
  if (!in) {
    e.message = "cannot read " + path;
    return e;
  }
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// --- commands ---

int write_output(const Globals& g, const std::string& path, const std::string& bytes) {
  if (const auto failed = pmd::save_file_atomic(path, bytes)) {
    std::cerr << "pmdctl: " << *failed << "\n";
    if (g.json) std::cout << json{{"ok", false}, {"exit_code", kOutput}, {"message", *failed}}.dump() << "\n";
    return kOutput;
  }
  return kOk;
}

// A command whose RPC an older pmdd may not serve: asked by capability
// (SPEC.md "Compatibility": clients test for a name, not a version).
bool serves(const pmd::Client& c, const char* capability) {
  const auto& caps = c.cached_info().capabilities();
  return std::find(caps.begin(), caps.end(), capability) != caps.end();
}

int not_served(const Globals& g, const pmd::Client& c, const char* what, const char* capability) {
  const std::string msg = std::string(what) + " is not served by pmdd " + c.cached_info().daemon_version() + " at " + c.target() +
                          " (UNIMPLEMENTED; GetInfo lists no capability " + capability + ")";
  std::cerr << "pmdctl: " << msg << "\n";
  if (g.json) std::cout << json{{"ok", false}, {"exit_code", kUnimplemented}, {"grpc_code", "UNIMPLEMENTED"}, {"message", msg}}.dump() << "\n";
  return kUnimplemented;
}

}  // namespace pmdctl
