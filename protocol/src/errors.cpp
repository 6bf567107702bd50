#include "pmd/protocol/errors.hpp"

#include <array>
#include <string_view>
#include <utility>

#include "pmd/v1/errors.pb.h"

namespace pmd::protocol {
namespace {

// The codes whose status differs from their family's (SPEC.md has the
// reasons, one per row).
constexpr std::array<std::pair<std::uint32_t, grpc::StatusCode>, 13> kExceptions{{
    {402, grpc::StatusCode::NOT_FOUND},            // recipe_not_found
    {405, grpc::StatusCode::FAILED_PRECONDITION},  // busy
    {406, grpc::StatusCode::FAILED_PRECONDITION},  // start_while_not_ready
    {407, grpc::StatusCode::NOT_FOUND},            // measurement_not_found
    {409, grpc::StatusCode::FAILED_PRECONDITION},  // no_raw_frames
    {502, grpc::StatusCode::RESOURCE_EXHAUSTED},   // disk_full
    {503, grpc::StatusCode::DATA_LOSS},            // store_corrupt
    {601, grpc::StatusCode::ABORTED},              // aborted
    {602, grpc::StatusCode::UNAVAILABLE},          // aborted_by_shutdown
    {603, grpc::StatusCode::FAILED_PRECONDITION},  // handshake_timeout
    {604, grpc::StatusCode::RESOURCE_EXHAUSTED},   // out_of_memory
    {605, grpc::StatusCode::INTERNAL},             // internal
    {606, grpc::StatusCode::ABORTED},              // interrupted
}};

constexpr std::string_view kDetailTypeUrl = "type.googleapis.com/pmd.v1.ErrorDetail";

// An Any names its type by what follows the last '/' of its URL; the
// prefix is anybody's (SPEC.md), so another client library's is accepted.
bool is_error_detail(const std::string& type_url) {
  const auto slash = type_url.rfind('/');
  return slash != std::string::npos && std::string_view(type_url).substr(slash + 1) == "pmd.v1.ErrorDetail";
}

}  // namespace

grpc::StatusCode status_code_for_fault(std::uint32_t code) {
  if (code == 0) return grpc::StatusCode::OK;
  for (const auto& [c, status] : kExceptions)
    if (c == code) return status;
  switch (code / 100) {
    case 1: return grpc::StatusCode::FAILED_PRECONDITION;  // interlocks: a person fixes the tool first
    case 2: return grpc::StatusCode::UNAVAILABLE;          // hardware: try again once it answers
    case 3: return grpc::StatusCode::FAILED_PRECONDITION;  // processing and calibration: fix the setup
    case 4: return grpc::StatusCode::INVALID_ARGUMENT;     // the request itself
    case 5: return grpc::StatusCode::INTERNAL;             // storage
    case 6: return grpc::StatusCode::INTERNAL;             // control
    default: return grpc::StatusCode::UNKNOWN;
  }
}

std::string describe(const v1::ErrorDetail& detail) {
  std::string s;
  if (detail.code() != 0) s = std::to_string(detail.code());
  if (!detail.name().empty()) s += (s.empty() ? "" : " ") + detail.name();
  for (const std::string* part : {&detail.field(), &detail.reason()}) {
    if (part->empty()) continue;
    s += (s.empty() ? "" : ": ") + *part;
  }
  return s;
}

grpc::Status make_status(grpc::StatusCode code, const v1::ErrorDetail& detail, std::string message) {
  if (message.empty()) message = describe(detail);
  v1::RpcStatus rpc;
  rpc.set_code(static_cast<std::int32_t>(code));
  rpc.set_message(message);
  // What Any::PackFrom writes, spelled out so that the URL is defined in
  // one place, next to is_error_detail().
  auto* any = rpc.add_details();
  any->set_type_url(std::string(kDetailTypeUrl));
  any->set_value(detail.SerializeAsString());
  return grpc::Status(code, std::move(message), rpc.SerializeAsString());
}

grpc::Status fault_status(const v1::ErrorDetail& detail, std::string message) {
  grpc::StatusCode code = status_code_for_fault(detail.code());
  // A detail without a fault still reports a failure, never OK.
  if (code == grpc::StatusCode::OK) code = grpc::StatusCode::UNKNOWN;
  return make_status(code, detail, std::move(message));
}

std::optional<v1::ErrorDetail> error_detail(const grpc::Status& status) {
  if (status.ok() || status.error_details().empty()) return std::nullopt;
  v1::RpcStatus rpc;
  if (!rpc.ParseFromString(status.error_details())) return std::nullopt;
  for (const auto& any : rpc.details()) {
    if (!is_error_detail(any.type_url())) continue;
    v1::ErrorDetail detail;
    if (detail.ParseFromString(any.value())) return detail;
  }
  return std::nullopt;
}

}  // namespace pmd::protocol
