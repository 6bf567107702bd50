// The error model of pmd.v1 (SPEC.md "Errors"), for the server and the
// clients alike: which gRPC status code a numbered fault travels with, and
// how an ErrorDetail rides in the status (grpc-status-details-bin holding a
// pmd.v1.RpcStatus, wire-identical to google.rpc.Status).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include <grpcpp/support/status.h>

#include "pmd/v1/errors.pb.h"

namespace pmd::protocol {

// The status code of a fault of docs/errors.md by its number: the table in
// SPEC.md "Fault codes and gRPC status codes" (the protocol test checks
// that the two agree, and that every code of docs/errors.md is in it). A
// number the table does not know yet takes its family's code (the
// hundreds: 1xx interlocks FAILED_PRECONDITION, 2xx hardware UNAVAILABLE,
// 3xx processing FAILED_PRECONDITION, 4xx requests INVALID_ARGUMENT, 5xx
// storage INTERNAL, 6xx control INTERNAL), so a daemon newer than this
// library still maps sensibly; outside every family: UNKNOWN. 0: OK.
grpc::StatusCode status_code_for_fault(std::uint32_t code);

// What a status may echo: the detail's field and reason, and the message,
// each at most this many bytes (SPEC.md "Errors").
inline constexpr std::size_t kMaxErrorFieldBytes = 256;
inline constexpr std::size_t kMaxErrorReasonBytes = 1024;
inline constexpr std::size_t kMaxErrorMessageBytes = 1536;

// `text` as valid UTF-8 (a byte that starts no character becomes U+FFFD) of
// at most `max_bytes`, cut at a character's start with "... (N bytes more)"
// when longer. max_bytes must leave room for that note (>= 32).
std::string bounded_text(std::string_view text, std::size_t max_bytes);
// Where the first byte of `text` is that starts no UTF-8 character
// (overlong forms, surrogates and code points past U+10FFFF included);
// std::string_view::npos when all of it is UTF-8. Every string field of
// pmd.v1 must be UTF-8 (proto3), so a client checks before it sends.
std::size_t invalid_utf8_at(std::string_view text);

// A failed status carrying `detail`: the message is `message`, or, when
// empty, made from the detail ("401 recipe_invalid: recipe.fringes.steps:
// must be 3 .. 64, got 2"). Field, reason and message are bounded_text()
// of the limits above.
grpc::Status make_status(grpc::StatusCode code, const v1::ErrorDetail& detail, std::string message = {});
// The same with the status code of the detail's fault (status_code_for_fault).
grpc::Status fault_status(const v1::ErrorDetail& detail, std::string message = {});

// The ErrorDetail a failed status carries; nothing when it carries none
// (transport errors, a status from something other than pmdd) or when the
// details do not parse.
std::optional<v1::ErrorDetail> error_detail(const grpc::Status& status);

// "401 recipe_invalid: recipe.fringes.steps: must be 3 .. 64, got 2"; the
// parts that are empty are left out.
std::string describe(const v1::ErrorDetail& detail);

}  // namespace pmd::protocol
