// The numbered error codes of a measurement and of the tool's API: one table,
// here. docs/errors.md is generated from it (test_controller checks that
// the file matches; PMD_WRITE_ERRORS_DOC=1 rewrites it). The PLC reads the
// number from input register 1, the gRPC API carries it in its error
// details. Numbers are a contract: never reuse one, only add.
#pragma once

#include <cstdint>
#include <span>
#include <string>

#include "base/status.hpp"

namespace pmd::controller {

enum class Fault : std::uint16_t {
  kNone = 0,
  // 1xx interlocks
  kDoorOpen = 101,
  kNoWafer = 102,
  kVacuumNotOk = 103,
  kInterlockOpenedMidRun = 104,
  // 2xx hardware
  kDisplayFailed = 201,
  kFrameTimeout = 202,
  kCameraLost = 203,
  kFrameMismatch = 204,
  kTriggerFailed = 205,
  kStageIoFailed = 206,
  kFrameIncomplete = 207,
  kHardwareUnavailable = 208,
  // 3xx processing and calibration
  kDecodeFailed = 301,
  kReconstructionFailed = 302,
  kNoPreMeasurement = 303,
  kCalibrationInvalid = 304,
  kCalibrationMismatch = 305,
  kQualityGate = 306,
  kPreQualityFailed = 307,
  kCalibrationFitFailed = 308,
  // 4xx requests
  kRecipeInvalid = 401,
  kRecipeNotFound = 402,
  kWaferIdInvalid = 403,
  kLotOrSlotInvalid = 404,
  kBusy = 405,
  kStartWhileNotReady = 406,
  kMeasurementNotFound = 407,
  kKindInvalid = 408,
  kNoRawFrames = 409,
  kReferenceInvalid = 410,
  kStudyInvalid = 411,
  kCalibrationViewsInvalid = 412,
  // 5xx storage
  kStoreWriteFailed = 501,
  kDiskFull = 502,
  kStoreCorrupt = 503,
  // 6xx control
  kAbortedByOperator = 601,
  kAbortedByShutdown = 602,
  kHandshakeTimeout = 603,
  kOutOfMemory = 604,
  kInternal = 605,
  kInterrupted = 606,
};

struct FaultInfo {
  Fault fault;
  const char* name;     // "door_open": stable, for logs and APIs
  const char* meaning;  // what happened
  const char* action;   // what the operator does about it
};

std::span<const FaultInfo> fault_table();
const FaultInfo& info(Fault f);
inline std::uint16_t code(Fault f) { return static_cast<std::uint16_t>(f); }

// A fault with the error that caused it (field and reason for the message).
struct FaultError {
  Fault fault = Fault::kInternal;
  Error error;
  std::string message() const { return std::to_string(code(fault)) + " " + info(fault).name + ": " + error.message(); }
};

inline FaultError fault(Fault f, Error e) { return FaultError{f, std::move(e)}; }
// A write to the state directory that failed: disk_full when the disk was
// full, else store_write_failed.
inline FaultError store_write_fault(Error e) {
  const Fault f = e.code == ErrorCode::kNoSpace ? Fault::kDiskFull : Fault::kStoreWriteFailed;
  return fault(f, std::move(e));
}

// docs/errors.md as generated from the table.
std::string errors_markdown();

// `f`, unless `e` says that memory ran out (is_out_of_memory): then 604,
// whatever step it ran out in.
inline Fault or_out_of_memory(Fault f, const Error& e) { return is_out_of_memory(e) ? Fault::kOutOfMemory : f; }

}  // namespace pmd::controller
