#include "api/access.hpp"

#include <fcntl.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>

#include <google/protobuf/descriptor.h>
#include <nlohmann/json.hpp>
#include "controller/daemon_log.hpp"

#include "pmd/protocol/errors.hpp"

namespace pmd::api {
namespace fs = std::filesystem;

namespace {

constexpr v1::Role kRoles[] = {v1::ROLE_VIEWER, v1::ROLE_OPERATOR, v1::ROLE_ENGINEER, v1::ROLE_ADMIN};
constexpr std::size_t kMinTokenLength = 16;

std::string random_token() {
  unsigned char bytes[32];
  std::size_t got = 0;
  while (got < sizeof bytes) {
    const ssize_t n = getrandom(bytes + got, sizeof bytes - got, 0);
    if (n > 0) got += static_cast<std::size_t>(n);
  }
  static constexpr char kHex[] = "0123456789abcdef";
  std::string s;
  for (unsigned char b : bytes) {
    s += kHex[b >> 4];
    s += kHex[b & 15];
  }
  return s;
}

Error file_error(const fs::path& path, std::string reason) { return Error{ErrorCode::kInvalidArgument, path.string(), std::move(reason)}; }

Status create_tokens(const fs::path& path) {
  std::string text = "# pmdd API tokens, one per role (protocol/SPEC.md \"Authorization\").\n";
  for (v1::Role r : kRoles) text += std::string(role_name(r)) + " " + random_token() + "\n";
  const fs::path tmp = path.string() + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return Error{ErrorCode::kIo, tmp.string(), std::strerror(errno)};
  const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok || ::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    return Error{ErrorCode::kIo, path.string(), std::strerror(e)};
  }
  return Status::Ok();
}

grpc::Status refusal(grpc::StatusCode code, std::string reason) {
  v1::ErrorDetail d;
  d.set_field("authorization");
  d.set_reason(std::move(reason));
  return protocol::make_status(code, d);
}

}  // namespace

const char* role_name(v1::Role role) {
  switch (role) {
    case v1::ROLE_VIEWER: return "viewer";
    case v1::ROLE_OPERATOR: return "operator";
    case v1::ROLE_ENGINEER: return "engineer";
    case v1::ROLE_ADMIN: return "admin";
    default: return nullptr;
  }
}

std::string Tokens::of(v1::Role role) const {
  for (const auto& [t, r] : by_token)
    if (r == role) return t;
  return {};
}

Expected<Tokens> load_or_create_tokens(const fs::path& path) {
  struct stat st{};
  if (::lstat(path.c_str(), &st) != 0) {
    if (errno != ENOENT) return Error{ErrorCode::kIo, path.string(), std::strerror(errno)};
    PMD_TRY(create_tokens(path));
    controller::log_of(controller::LogComponent::kApi)->info("API tokens written to {} (0600)", path.string());
    if (::lstat(path.c_str(), &st) != 0) return Error{ErrorCode::kIo, path.string(), std::strerror(errno)};
  }
  if (!S_ISREG(st.st_mode)) return file_error(path, "the tokens file must be a regular file (not a link or a directory)");
  if ((st.st_mode & 077) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    return file_error(path, std::string("the tokens file is mode ") + mode +
                                ": it must be readable by its owner only (chmod 600), or anyone on the tool could use its tokens");
  }
  std::ifstream in(path);
  if (!in) return Error{ErrorCode::kIo, path.string(), "cannot read"};
  Tokens t;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream words(line);
    std::string role, token, extra;
    words >> role >> token >> extra;
    const std::string where = path.string() + ":" + std::to_string(n);
    v1::Role r = v1::ROLE_UNSPECIFIED;
    for (v1::Role k : kRoles)
      if (role == role_name(k)) r = k;
    if (r == v1::ROLE_UNSPECIFIED) return Error{ErrorCode::kFormat, where, "unknown role \"" + role + "\" (viewer, operator, engineer, admin)"};
    if (token.size() < kMinTokenLength || !extra.empty())
      return Error{ErrorCode::kFormat, where, "expected \"ROLE TOKEN\" with a token of at least 16 characters"};
    if (!t.of(r).empty()) return Error{ErrorCode::kFormat, where, std::string("a second token for ") + role};
    if (t.by_token.count(token) != 0) return Error{ErrorCode::kFormat, where, "the same token for two roles"};
    t.by_token[token] = r;
  }
  for (v1::Role k : kRoles)
    if (t.of(k).empty()) return Error{ErrorCode::kFormat, path.string(), std::string("no token for ") + role_name(k)};
  return t;
}

// --- audit log

Expected<AuditLog> AuditLog::open(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0600);
  if (fd < 0) return Error{ErrorCode::kIo, path.string(), std::strerror(errno)};
  return AuditLog(fd);
}

AuditLog::AuditLog(AuditLog&& o) noexcept : fd_(o.fd_) { o.fd_ = -1; }
AuditLog& AuditLog::operator=(AuditLog&& o) noexcept {
  if (this != &o) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = o.fd_;
    o.fd_ = -1;
  }
  return *this;
}
AuditLog::~AuditLog() {
  if (fd_ >= 0) ::close(fd_);
}

Status AuditLog::record(const std::string& role, const std::string& client, const std::string& method, const std::string& target,
                        const std::string& outcome) {
  const auto now = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  const nlohmann::json line{{"time_unix_ms", now}, {"role", role},     {"client", client},
                            {"method", method},    {"target", target}, {"outcome", outcome}};
  // One write() of the whole line with O_APPEND: lines of concurrent calls
  // never interleave.
  const std::string text = line.dump(-1, ' ', true, nlohmann::json::error_handler_t::replace) + "\n";
  std::lock_guard lock(mu_);
  if (::write(fd_, text.data(), text.size()) != static_cast<ssize_t>(text.size()) || ::fdatasync(fd_) != 0)
    return Error{errno == ENOSPC ? ErrorCode::kNoSpace : ErrorCode::kIo, "audit log", std::strerror(errno)};
  return Status::Ok();
}

// --- access

v1::Role min_role(const google::protobuf::MethodDescriptor& method) { return method.options().GetExtension(v1::min_role); }

std::chrono::milliseconds Access::failure_delay() {
  std::lock_guard lock(mu_);
  const auto now = std::chrono::steady_clock::now();
  if (now - window_start_ > std::chrono::minutes(1)) {
    window_start_ = now;
    failures_ = 0;
  }
  ++failures_;
  if (failures_ <= policy_.free_failures) return std::chrono::milliseconds(0);
  const int doublings = std::min(failures_ - policy_.free_failures - 1, 16);
  return std::min(policy_.max_delay, policy_.first_delay * (1 << doublings));
}

grpc::Status Access::check(grpc::ServerContext& context, const google::protobuf::MethodDescriptor& method, Caller* caller) {
  caller->client = context.peer();
  const v1::Role need = min_role(method);
  if (need == v1::ROLE_PUBLIC) {
    caller->role = v1::ROLE_PUBLIC;
    return grpc::Status::OK;
  }
  auto refuse = [&](grpc::StatusCode code, const std::string& reason) {
    const auto delay = failure_delay();
    controller::log_of(controller::LogComponent::kApi)->warn("API: {} refused for {}: {}{}", method.full_name(), caller->client, reason,
                 delay.count() > 0 ? " (answered after " + std::to_string(delay.count()) + " ms)" : std::string());
    if (delay.count() > 0) std::this_thread::sleep_for(delay);
    return refusal(code, reason);
  };
  if (need == v1::ROLE_UNSPECIFIED) return refuse(grpc::StatusCode::INTERNAL, "the method has no least role");
  const auto& md = context.client_metadata();
  auto it = md.find("authorization");
  if (it == md.end()) return refuse(grpc::StatusCode::UNAUTHENTICATED, "no token: send \"authorization: Bearer TOKEN\" (the tokens file)");
  const std::string value(it->second.data(), it->second.size());
  constexpr std::string_view kBearer = "Bearer ";
  if (value.rfind(kBearer, 0) != 0) return refuse(grpc::StatusCode::UNAUTHENTICATED, "expected \"Bearer TOKEN\"");
  auto t = tokens_.by_token.find(value.substr(kBearer.size()));
  if (t == tokens_.by_token.end()) return refuse(grpc::StatusCode::UNAUTHENTICATED, "unknown token");
  if (t->second < need)
    return refuse(grpc::StatusCode::PERMISSION_DENIED, std::string("the role ") + role_name(t->second) + " may not call " + method.full_name() +
                                                            " (needs " + role_name(need) + ")");
  caller->role = t->second;
  return grpc::Status::OK;
}

}  // namespace pmd::api
