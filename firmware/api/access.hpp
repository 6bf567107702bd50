// Who may call what (protocol/SPEC.md "Authorization"): the tokens file,
// the role a call's token carries, the slow-down of wrong tokens, and the
// audit log of changes.
//
// The least role of each method is the (pmd.v1.min_role) option in the
// .proto files, read here from the method's descriptor, so the server, the
// SDK and a reflection client read one fact.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <map>
#include <mutex>
#include <string>

#include <grpcpp/server_context.h>

#include "base/status.hpp"
#include "pmd/v1/common.pb.h"

namespace google::protobuf {
class MethodDescriptor;
}

namespace pmd::api {

// "viewer" .. "admin" (the tokens file's words); nullptr for public and unspecified.
const char* role_name(v1::Role role);

// One token per role: viewer, operator, engineer, admin.
struct Tokens {
  std::map<std::string, v1::Role> by_token;
  std::string of(v1::Role role) const;  // the token of a role; empty if none
};

// The tokens file (`ROLE TOKEN` per line, 0600). Made on first start with
// 32 random bytes per role from the kernel (getrandom), written to a temp
// file and renamed; an existing one is read as it is. Refused, naming the
// file: readable or writable by group or others (a token anyone on the tool
// can read is no token), not a regular file, an unknown role, a token under
// 16 characters, a role twice or missing.
Expected<Tokens> load_or_create_tokens(const std::filesystem::path& path);

// The audit log: one JSON line per change (recipe, calibration,
// configuration), appended and fsynced before the change is answered.
class AuditLog {
 public:
  static Expected<AuditLog> open(const std::filesystem::path& path);
  AuditLog(AuditLog&&) noexcept;
  AuditLog& operator=(AuditLog&&) noexcept;
  ~AuditLog();
  // {"time_unix_ms", "role", "client", "method", "target", "outcome"}.
  Status record(const std::string& role, const std::string& client, const std::string& method, const std::string& target,
                const std::string& outcome);

 private:
  explicit AuditLog(int fd) : fd_(fd) {}
  int fd_ = -1;
  std::mutex mu_;
};

// What a call was allowed as.
struct Caller {
  v1::Role role = v1::ROLE_PUBLIC;
  std::string client;  // the peer (unix: or ipv4:...)
};

// How refused calls are slowed down (Access::check).
struct FailurePolicy {
  int free_failures = 5;                       // within a minute, answered at once
  std::chrono::milliseconds first_delay{100};  // then this, doubling per failure
  std::chrono::milliseconds max_delay{3000};
};

class Access {
 public:
  explicit Access(Tokens tokens, FailurePolicy policy = {}) : tokens_(std::move(tokens)), policy_(policy) {}
  // OK with the caller, or UNAUTHENTICATED / PERMISSION_DENIED with an
  // ErrorDetail naming "authorization". Every refusal is logged; after the
  // policy's free failures within a minute, each further one is answered
  // only after a delay that doubles up to its maximum (the refused call's
  // own thread waits; calls with a good token are never slowed).
  grpc::Status check(grpc::ServerContext& context, const google::protobuf::MethodDescriptor& method, Caller* caller);

 private:
  std::chrono::milliseconds failure_delay();
  Tokens tokens_;
  FailurePolicy policy_;
  std::mutex mu_;
  std::chrono::steady_clock::time_point window_start_{};
  int failures_ = 0;
};

// The least role of a method, from its (pmd.v1.min_role) option.
v1::Role min_role(const google::protobuf::MethodDescriptor& method);

}  // namespace pmd::api
