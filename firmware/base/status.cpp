#include "base/status.hpp"

#include <cstring>
#include <system_error>

namespace pmd {

namespace {

// strerror() may return a shared buffer; strerror_r() is the thread-safe
// one, GNU (returns the text) or XSI (fills buf, returns 0) by libc.
[[maybe_unused]] std::string strerror_result(const char* text, const char*) { return text; }
[[maybe_unused]] std::string strerror_result(int rc, const char* buf) {
  return rc == 0 ? std::string(buf) : std::string("unknown error");
}

}  // namespace

std::string errno_text(int err) {
  char buf[256] = {0};
  return strerror_result(::strerror_r(err, buf, sizeof buf), buf);
}

const char* to_string(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument: return "invalid argument";
    case ErrorCode::kNotFound: return "not found";
    case ErrorCode::kIo: return "i/o error";
    case ErrorCode::kNoSpace: return "no space";
    case ErrorCode::kFormat: return "format error";
    case ErrorCode::kDegenerate: return "degenerate";
    case ErrorCode::kNumerical: return "numerical failure";
    case ErrorCode::kOutOfTolerance: return "out of tolerance";
    case ErrorCode::kTimeout: return "timeout";
    case ErrorCode::kDeviceLost: return "device lost";
    case ErrorCode::kBusy: return "busy";
    case ErrorCode::kCancelled: return "cancelled";
    case ErrorCode::kInternal: return "internal error";
  }
  return "unknown";
}

Error error_of_current_exception(const std::string& field) {
  try {
    throw;
  } catch (const std::bad_alloc&) {
    return Error{ErrorCode::kInternal, field, "out of memory"};
  } catch (const std::system_error& ex) {
    if (ex.code() == std::errc::resource_unavailable_try_again)
      return Error{ErrorCode::kInternal, field, std::string("out of memory (") + ex.what() + ")"};
    return Error{ErrorCode::kInternal, field, ex.what()};
  } catch (const std::exception& ex) {
    return Error{ErrorCode::kInternal, field, ex.what()};
  }
}

}  // namespace pmd
