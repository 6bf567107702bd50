// Typed errors at module boundaries. Every rejected input names the field
// (a key path such as "camera.K" or a file name) and the reason, so a tool
// can print exactly one line: "<field>: <reason>".
#pragma once

#include <cassert>
#include <new>
#include <string>
#include <utility>
#include <variant>

namespace pmd {

enum class ErrorCode {
  kInvalidArgument,  // a value is out of its allowed range or malformed
  kNotFound,         // a file or key that must exist does not
  kIo,               // the operating system refused a read or write
  kNoSpace,          // a write failed for want of space (ENOSPC, a quota)
  kFormat,           // a file exists but does not follow its format
  kDegenerate,       // the data cannot determine the answer
  kNumerical,        // a solver failed to converge or factorize
  kOutOfTolerance,   // a valid measurement that misses its acceptance (e.g. calibration verification)
  kTimeout,          // a device or peer did not answer in the time allowed
  kDeviceLost,       // a device that was open went away (unplugged, link down, process gone)
  kBusy,             // a device is held by someone else (DRM master, an exclusive camera)
  kCancelled,        // the caller asked the work to stop (an operator's abort) and it did
  kInternal,
};

const char* to_string(ErrorCode code);

struct Error {
  ErrorCode code = ErrorCode::kInternal;
  std::string field;   // what was wrong: key path, file, argument
  std::string reason;  // why, in words a user can act on

  // The single line a tool prints.
  std::string message() const { return field.empty() ? reason : field + ": " + reason; }
};

inline Error invalid(std::string field, std::string reason) {
  return {ErrorCode::kInvalidArgument, std::move(field), std::move(reason)};
}

// A value or an Error. Small on purpose: C++20 has no std::expected.
template <class T>
class [[nodiscard]] Expected {
 public:
  Expected(T value) : v_(std::move(value)) {}          // NOLINT: implicit by design
  Expected(Error error) : v_(std::move(error)) {}      // NOLINT: implicit by design

  bool ok() const { return v_.index() == 0; }
  explicit operator bool() const { return ok(); }

  T& value() & { assert(ok()); return std::get<0>(v_); }
  const T& value() const& { assert(ok()); return std::get<0>(v_); }
  T&& value() && { assert(ok()); return std::get<0>(std::move(v_)); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }

  const Error& error() const { assert(!ok()); return std::get<1>(v_); }

 private:
  std::variant<T, Error> v_;
};

// Success or an Error.
class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(Error error) : error_(std::move(error)), ok_(false) {}  // NOLINT: implicit by design
  static Status Ok() { return {}; }

  bool ok() const { return ok_; }
  explicit operator bool() const { return ok_; }
  const Error& error() const { assert(!ok_); return error_; }

 private:
  Error error_;
  bool ok_ = true;
};

// Runs `f` (returning an Expected or a Status) and turns std::bad_alloc into
// an Error: running out of memory is a failure of the machine to report,
// never an exception escaping an Expected API. `name` (a string or a
// filesystem path) names what was being built; it is turned into text only
// after the failure, since building the text could itself be what fails.
template <class Name, class F>
auto catch_bad_alloc(const Name& name, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::bad_alloc&) {
    std::string field;
    try {
      if constexpr (requires { name.string(); }) field = name.string();
      else field = name;
    } catch (const std::bad_alloc&) {
      field.clear();  // the reason alone still says what happened
    }
    return Error{ErrorCode::kInternal, std::move(field), "out of memory"};  // fits the short-string buffer
  }
}

// Whether `e` reports memory that ran out: what catch_bad_alloc returns, and
// what other code that meets an allocation failure (CHOLMOD's status, a
// thread that could not start) returns in the same form, so that each
// caller can give it its own fault (pmdd's 604 out_of_memory).
inline bool is_out_of_memory(const Error& e) {
  return e.code == ErrorCode::kInternal && e.reason.rfind("out of memory", 0) == 0;
}

// The text of an errno value, thread-safe (strerror_r, not strerror).
std::string errno_text(int err);

// The exception being handled, which escaped `field`'s work, as an Error
// of that form: std::bad_alloc, and a thread that could not start (a
// std::system_error of EAGAIN: no memory for its stack), are memory that
// ran out; any other std::exception is kInternal with its text. Call it
// inside a catch block only.
Error error_of_current_exception(const std::string& field);

}  // namespace pmd

// Propagate an error from an Expected/Status expression; bind the value.
// __COUNTER__ gives each expansion its own temporary, so the macros nest
// (a PMD_TRY inside a lambda passed to another PMD_TRY).
#define PMD_TRY_ASSIGN(lhs, expr) PMD_TRY_ASSIGN_IMPL(lhs, expr, PMD_CONCAT(pmd_try_, __COUNTER__))
#define PMD_TRY_ASSIGN_IMPL(lhs, expr, tmp) \
  auto tmp = (expr);                         \
  if (!tmp.ok()) return tmp.error();         \
  lhs = std::move(tmp.value())
#define PMD_TRY(expr) PMD_TRY_IMPL(expr, PMD_CONCAT(pmd_try_, __COUNTER__))
#define PMD_TRY_IMPL(expr, tmp)          \
  do {                                   \
    auto tmp = (expr);                   \
    if (!tmp.ok()) return tmp.error();   \
  } while (0)
#define PMD_CONCAT_INNER(a, b) a##b
#define PMD_CONCAT(a, b) PMD_CONCAT_INNER(a, b)
