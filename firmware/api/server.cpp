#include "api/server.hpp"

#include <sys/stat.h>

#include <algorithm>

#include <grpc/grpc.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>
#include <google/protobuf/descriptor.h>
#include "controller/daemon_log.hpp"

#include "api/services.hpp"
#include "controller/plc_server.hpp"
#include "hal/registry.hpp"
#include "json/json_fields.hpp"
#include "pmd/protocol/api.hpp"

namespace pmd::api {
namespace fs = std::filesystem;

namespace {

// Hosts a TCP listener may bind without TLS: this machine only.
bool loopback_host(const std::string& host) { return host == "127.0.0.1" || host == "localhost" || host == "[::1]"; }

// "host:port" split, or the reason it is not one.
Status split_tcp(const std::string& address, const std::string& field, std::string* host) {
  const auto colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == address.size())
    return invalid(field, "\"" + address + "\" is not host:port");
  const std::string port = address.substr(colon + 1);
  if (port.find_first_not_of("0123456789") != std::string::npos || port.size() > 5 || std::stoi(port) > 65535)
    return invalid(field, "port \"" + port + "\" is not 0 .. 65535");
  *host = address.substr(0, colon);
  return Status::Ok();
}

// "tls": true | false | {"cert": FILE, "key": FILE}. Absent: as the
// address needs (on beyond loopback). Defaults under <state-dir>/tls/.
Status read_tls(const nlohmann::json* v, const std::string& path, const fs::path& state_dir, bool loopback, TlsConfig* out) {
  const std::string field = jf::join(path, "tls");
  out->cert_file = state_dir / "tls" / "cert.pem";
  out->key_file = state_dir / "tls" / "key.pem";
  out->enabled = !loopback;
  if (v == nullptr) return Status::Ok();
  if (v->is_boolean()) {
    out->enabled = v->get<bool>();
    if (!out->enabled && !loopback)
      return invalid(field, "false is refused for a TCP address beyond loopback (api.tcp): tokens would cross the network in clear");
    return Status::Ok();
  }
  if (!v->is_object()) return invalid(field, "must be true, false or {\"cert\": FILE, \"key\": FILE}");
  for (const auto& [k, x] : v->items())
    if (k != "cert" && k != "key") return invalid(jf::join(field, k), "unknown key (cert, key)");
  for (const char* k : {"cert", "key"}) {
    const nlohmann::json* f = jf::optional_member(*v, k);
    if (f == nullptr) return invalid(jf::join(field, k), "missing: a site's own certificate needs both cert and key");
    if (!f->is_string() || f->get<std::string>().empty()) return invalid(jf::join(field, k), "must be a file name");
  }
  out->enabled = true;
  out->generate = false;
  out->cert_file = (*v)["cert"].get<std::string>();
  out->key_file = (*v)["key"].get<std::string>();
  return Status::Ok();
}

// The TCP listener's credentials: TLS with the identity of tls.hpp (its
// fingerprint logged at every start, for clients to pin), or none.
Expected<std::shared_ptr<grpc::ServerCredentials>> tcp_credentials(const ApiConfig& config, std::string* fingerprint) {
  if (!config.tls.enabled) return grpc::InsecureServerCredentials();
  PMD_TRY_ASSIGN(TlsIdentity id, load_or_create_tls_identity(config.tls, config.tool_id));
  if (id.created)
    controller::log_of(controller::LogComponent::kApi)->info("API TLS: made a self-signed certificate {} and its key {} (0600)", config.tls.cert_file.string(),
                 config.tls.key_file.string());
  controller::log_of(controller::LogComponent::kApi)->info("API TLS certificate {}: SHA256 {}", config.tls.cert_file.string(), id.fingerprint);
  grpc::SslServerCredentialsOptions tls;
  tls.pem_key_cert_pairs.push_back({id.key_pem, id.cert_pem});
  *fingerprint = id.fingerprint;
  return grpc::SslServerCredentials(tls);
}

}  // namespace

Expected<ApiConfig> api_config_from_json(const nlohmann::json& j, const std::string& path, const fs::path& state_dir) {
  ApiConfig c;
  if (!j.is_object()) return invalid(path, "must be an object");
  for (const auto& [k, v] : j.items())
    if (k != "unix_socket" && k != "tcp" && k != "tls" && k != "tokens_file" && k != "audit_log" && k != "tool_id")
      return invalid(jf::join(path, k), "unknown key (unix_socket, tcp, tls, tokens_file, audit_log, tool_id)");
  auto str = [&](const char* key, std::string* out) -> Status {
    if (const nlohmann::json* v = jf::optional_member(j, key)) {
      if (!v->is_string()) return invalid(jf::join(path, key), "must be a string");
      *out = v->get<std::string>();
    }
    return Status::Ok();
  };
  std::string sock = (state_dir / "pmdd.sock").string(), tokens = (state_dir / "tokens").string(),
              audit = (state_dir / "audit.log").string();
  PMD_TRY(str("unix_socket", &sock));
  PMD_TRY(str("tcp", &c.tcp));
  PMD_TRY(str("tokens_file", &tokens));
  PMD_TRY(str("audit_log", &audit));
  PMD_TRY(str("tool_id", &c.tool_id));
  // sun_path holds 108 bytes with its NUL.
  if (sock.size() > 107) return invalid(jf::join(path, "unix_socket"), "a Unix socket path is at most 107 bytes, got " + std::to_string(sock.size()));
  std::string host = "127.0.0.1";
  if (!c.tcp.empty()) PMD_TRY(split_tcp(c.tcp, jf::join(path, "tcp"), &host));
  PMD_TRY(read_tls(jf::optional_member(j, "tls"), path, state_dir, loopback_host(host), &c.tls));
  if (tokens.empty()) return invalid(jf::join(path, "tokens_file"), "must not be empty");
  if (audit.empty()) return invalid(jf::join(path, "audit_log"), "must not be empty");
  c.unix_socket = sock;
  c.tokens_file = tokens;
  c.audit_log = audit;
  return c;
}

Status check_config_document(const nlohmann::json& file, const std::string& path, const fs::path& state_dir) {
  if (!file.is_object()) return invalid(path, "must be a JSON object");
  const nlohmann::json doc = controller::strip_comments(file);
  PMD_TRY_ASSIGN(const controller::ControllerConfig cc, controller::controller_config_from_json(controller::controller_part(doc), path));
  if (!cc.hardware.is_null()) PMD_TRY(hal::check_hardware_config(cc.hardware, jf::join(path, "hardware")));
  const fs::path dir = cc.state_dir.empty() ? state_dir : cc.state_dir;
  PMD_TRY(controller::log_config_from_json(jf::optional_member(doc, "log"), jf::join(path, "log")));
  for (const char* part : {"plc", "api"}) {
    const nlohmann::json* v = jf::optional_member(doc, part);
    if (v == nullptr || (v->is_boolean() && !v->get<bool>())) continue;
    if (std::string(part) == "plc")
      PMD_TRY(controller::plc_config_from_json(*v, jf::join(path, part)));
    else
      PMD_TRY(api_config_from_json(*v, jf::join(path, part), dir));
  }
  return Status::Ok();
}

grpc::Status Shared::check(grpc::ServerContext* context, const char* service, const char* method, Caller* caller) {
  const auto* sd = google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(service);
  const auto* m = sd != nullptr ? sd->FindMethodByName(method) : nullptr;
  if (m == nullptr) return grpc::Status(grpc::StatusCode::INTERNAL, std::string("no method ") + method);
  return access.check(*context, *m, caller);
}

// Answers only a caller whose token may call the method: an
// unauthenticated client learns nothing beyond GetInfo's capabilities.
grpc::Status not_yet(Shared& s, grpc::ServerContext* ctx, const char* service, const char* method) {
  Caller caller;
  if (auto st = s.check(ctx, service, method, &caller); !st.ok()) return st;
  return grpc::Status(grpc::StatusCode::UNIMPLEMENTED,
                      std::string(service) + "." + method + " is not served by this pmdd (see GetInfo.capabilities)");
}

void Shared::audit_change(const Caller& caller, const char* method, const std::string& target, const std::string& outcome) {
  const char* role = role_name(caller.role);
  if (Status s = audit.record(role != nullptr ? role : "public", caller.client, method, target, outcome); !s.ok())
    controller::log_of(controller::LogComponent::kApi)->error("audit log: {} (the change was: {} {} {})", s.error().message(), method, target, outcome);
}

struct ApiServer::Impl {
  std::unique_ptr<Shared> shared;
  std::vector<std::unique_ptr<grpc::Service>> services;
  std::unique_ptr<grpc::Server> server;
  int tcp_port = 0;
  fs::path socket;
  std::string fingerprint;
};

ApiServer::ApiServer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

ApiServer::~ApiServer() {
  if (!impl_ || !impl_->server) return;
  impl_->shared->stopping = true;  // streams end at their next poll
  impl_->server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  impl_->server->Wait();
  if (!impl_->socket.empty()) {
    std::error_code ec;
    fs::remove(impl_->socket, ec);
  }
}

int ApiServer::tcp_port() const { return impl_->tcp_port; }
const fs::path& ApiServer::unix_socket() const { return impl_->socket; }
const std::string& ApiServer::tls_fingerprint() const { return impl_->fingerprint; }

Expected<std::unique_ptr<ApiServer>> ApiServer::start(controller::Controller& controller, const ApiConfig& config) {
  // gRPC 1.51 tears its library down when its last user goes, joining an
  // executor thread that may sit in a 10 s epoll_wait (test_grpc.cpp): one
  // reference held for the process's life keeps that out of every stop.
  static const bool held = (grpc_init(), true);
  (void)held;

  // Checked here too, for a config made in code (tests, a host program).
  std::string host;
  if (!config.tcp.empty()) PMD_TRY(split_tcp(config.tcp, "api.tcp", &host));
  if (!config.tcp.empty() && !loopback_host(host) && !config.tls.enabled)
    return invalid("api.tls", "must be on for a TCP address beyond loopback (" + config.tcp + "): tokens would cross the network in clear");
  PMD_TRY_ASSIGN(Tokens tokens, load_or_create_tokens(config.tokens_file));
  PMD_TRY_ASSIGN(AuditLog audit, AuditLog::open(config.audit_log));
  auto impl = std::make_unique<Impl>();
  impl->shared.reset(new Shared{controller, config, Access(std::move(tokens), config.failures), std::move(audit),
                                RequestIds(&controller.store()), {}, config.document, config.document});
  impl->services.push_back(make_tool_service(*impl->shared));
  impl->services.push_back(make_recipes_service(*impl->shared));
  impl->services.push_back(make_measurements_service(*impl->shared));
  impl->services.push_back(make_calibration_service(*impl->shared));
  impl->services.push_back(make_config_service(*impl->shared));

  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder b;
  if (!config.unix_socket.empty()) {
    std::error_code ec;
    const auto st = fs::symlink_status(config.unix_socket, ec);
    if (fs::exists(st)) {
      // The store's lock already proved no other pmdd runs on this state
      // directory, so a socket left here is a dead one's.
      if (!fs::is_socket(st)) return invalid("api.unix_socket", config.unix_socket.string() + " exists and is not a socket");
      fs::remove(config.unix_socket, ec);
    }
    b.AddListeningPort("unix:" + config.unix_socket.string(), grpc::InsecureServerCredentials());
  }
  if (!config.tcp.empty()) {
    PMD_TRY_ASSIGN(auto creds, tcp_credentials(config, &impl->fingerprint));
    b.AddListeningPort(config.tcp, creds, &impl->tcp_port);
  }
  b.SetMaxReceiveMessageSize(static_cast<int>(protocol::kMaxMessageBytes));
  b.SetMaxSendMessageSize(static_cast<int>(protocol::kMaxMessageBytes));
  // SPEC.md "Transport": a ping every 30 s on an idle connection, dropped
  // after 10 s without an answer; clients may ping every 10 s at most.
  b.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, 30000);
  b.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 10000);
  b.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  b.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 10000);
  b.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PING_STRIKES, 0);
  // Streams per connection: a client opening more is refused those beyond
  // (RESOURCE_EXHAUSTED at the client), never served at others' cost.
  b.AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS, 32);
  for (auto& s : impl->services) b.RegisterService(s.get());
  impl->server = b.BuildAndStart();
  if (!impl->server) {
    std::string where = config.unix_socket.empty() ? std::string() : "unix:" + config.unix_socket.string();
    if (!config.tcp.empty()) where += (where.empty() ? "" : " or ") + config.tcp;
    return Error{ErrorCode::kBusy, "api", "cannot listen on " + where + " (in use, or no permission)"};
  }
  if (!config.unix_socket.empty()) {
    // Owner and group may connect: the group is how a site lets its tool
    // software in (docs/api.md).
    ::chmod(config.unix_socket.c_str(), 0660);
    impl->socket = config.unix_socket;
  }
  return std::unique_ptr<ApiServer>(new ApiServer(std::move(impl)));
}

}  // namespace pmd::api
