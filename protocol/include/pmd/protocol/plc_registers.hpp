// The PLC's Modbus register map (0-based addresses), docs/plc-register-map.md:
// a wire contract beside the .proto files, the one definition the server
// (firmware/controller/plc_server.cpp) and the live view (`pmdctl plc`)
// share; the test repo_plc_register_map checks the document against it.
// Only additions, never a move. Header only: it needs nothing.
#pragma once

namespace pmd::plc {

inline constexpr int kCoilStart = 0, kCoilAbort = 1, kCoilResetError = 2, kCoils = 3;
inline constexpr int kDiReady = 0, kDiBusy = 1, kDiDone = 2, kDiError = 3, kDiWaferPresent = 4, kDiCalibrationValid = 5, kDis = 6;
inline constexpr int kHrRecipe = 0, kHrSlot = 1, kHrWaferId = 2, kHrLot = 18, kHrKind = 26, kHrs = 27;
inline constexpr int kIrState = 0, kIrError = 1, kIrCounter = 2, kIrProgress = 3, kIrHeartbeat = 4, kIrTestValue = 5,
                     kIrStressMean = 7, kIrSigmaX = 9, kIrSigmaY = 11, kIrBow = 13, kIrWarp = 15, kIrRadius = 17,
                     kIrJudgement = 19, kIrMeasurementId = 20, kIrs = 22;
// Lengths of the text fields, in registers (two ASCII characters each).
inline constexpr int kWaferIdRegisters = 16, kLotRegisters = 8;
// Input register 0, the state.
inline constexpr const char* kStateNames[] = {"ready", "loading", "capturing", "processing", "done", "error", "aborting"};

}  // namespace pmd::plc
