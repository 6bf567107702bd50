#include "base/status.hpp"

namespace pmd {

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

}  // namespace pmd
