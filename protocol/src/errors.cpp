#include "pmd/protocol/errors.hpp"

#include <algorithm>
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

// The length of the valid UTF-8 sequence at s[i], 0 when none starts there
// (overlong forms, surrogates and code points past U+10FFFF included).
std::size_t utf8_length(std::string_view s, std::size_t i) {
  const auto b = [&](std::size_t k) { return static_cast<unsigned char>(s[i + k]); };
  const unsigned char c = b(0);
  if (c < 0x80) return 1;
  std::size_t n = 0;
  unsigned char lo = 0x80, hi = 0xBF;
  if (c >= 0xC2 && c <= 0xDF) n = 2;
  else if (c >= 0xE0 && c <= 0xEF) n = 3, lo = c == 0xE0 ? 0xA0 : 0x80, hi = c == 0xED ? 0x9F : 0xBF;
  else if (c >= 0xF0 && c <= 0xF4) n = 4, lo = c == 0xF0 ? 0x90 : 0x80, hi = c == 0xF4 ? 0x8F : 0xBF;
  else return 0;
  if (i + n > s.size() || b(1) < lo || b(1) > hi) return 0;
  for (std::size_t k = 2; k < n; ++k)
    if ((b(k) & 0xC0) != 0x80) return 0;
  return n;
}

}  // namespace

std::size_t invalid_utf8_at(std::string_view text) {
  for (std::size_t i = 0; i < text.size();) {
    const std::size_t n = utf8_length(text, i);
    if (n == 0) return i;
    i += n;
  }
  return std::string_view::npos;
}

std::string bounded_text(std::string_view text, std::size_t max_bytes) {
  std::string out;
  out.reserve(std::min(text.size(), max_bytes));
  std::size_t i = 0;
  while (i < text.size()) {
    const std::size_t n = utf8_length(text, i);
    const std::size_t take = n == 0 ? 1 : n;
    if (out.size() + (n == 0 ? 3 : n) > max_bytes) break;
    if (n == 0) out += "\xEF\xBF\xBD";  // U+FFFD for a byte that is not UTF-8
    else out.append(text.substr(i, n));
    i += take;
  }
  if (i < text.size()) {
    // Cut back to leave room for the note, at a character's start.
    const std::string note = "... (" + std::to_string(text.size() - i) + " bytes more)";
    while (!out.empty() && out.size() + note.size() > max_bytes) {
      while (!out.empty() && (static_cast<unsigned char>(out.back()) & 0xC0) == 0x80) out.pop_back();  // its continuation bytes
      if (!out.empty()) out.pop_back();  // and the byte the character starts with
    }
    out += note;
  }
  return out;
}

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

grpc::Status make_status(grpc::StatusCode code, const v1::ErrorDetail& given, std::string message) {
  // What a status echoes of a request is bounded and made UTF-8 here, once
  // for every error: a 5000-character map name would otherwise travel
  // three times (message, and message and reason again in the details),
  // past the 8 KiB of metadata a client accepts, and the client would read
  // RESOURCE_EXHAUSTED instead of the NOT_FOUND it was sent; and a string
  // that is not UTF-8 would make the details unparseable.
  v1::ErrorDetail detail = given;
  detail.set_field(bounded_text(detail.field(), kMaxErrorFieldBytes));
  detail.set_reason(bounded_text(detail.reason(), kMaxErrorReasonBytes));
  message = message.empty() ? describe(detail) : bounded_text(message, kMaxErrorMessageBytes);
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
