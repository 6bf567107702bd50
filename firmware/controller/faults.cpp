#include "controller/faults.hpp"

#include <array>

namespace pmd::controller {
namespace {

constexpr std::array<FaultInfo, 42> kFaults{{
    {Fault::kNone, "none", "no error", ""},
    {Fault::kDoorOpen, "door_open", "the door interlock was open at the start", "close the door, then start again"},
    {Fault::kNoWafer, "no_wafer", "no wafer on the chuck at the start", "load a wafer, then start again"},
    {Fault::kVacuumNotOk, "vacuum_not_ok", "the vacuum did not hold the wafer within the recipe's time", "check the wafer seats flat and the vacuum supply"},
    {Fault::kInterlockOpenedMidRun, "interlock_opened", "an interlock (door, wafer, vacuum) opened during the capture; the run was aborted safely",
     "close the door or reseat the wafer, reset the error, measure again"},
    {Fault::kDisplayFailed, "display_failed", "the pattern display refused a pattern or gave no flip event", "check the panel's cable and that no other program holds the display"},
    {Fault::kFrameTimeout, "frame_timeout", "a frame did not arrive after its trigger, after the retries", "check the trigger wiring and the camera's trigger source"},
    {Fault::kCameraLost, "camera_lost", "the camera stopped answering", "check the camera's power and cable; pmdd reopens it at the next start"},
    {Fault::kFrameMismatch, "frame_mismatch", "a frame did not belong to its pattern (frame id or trigger count out of step), after the retries",
     "check that nothing else triggers the camera"},
    {Fault::kTriggerFailed, "trigger_failed", "the trigger line could not be pulsed", "check the GPIO chip and line in the config"},
    {Fault::kStageIoFailed, "stage_io_failed", "the stage I/O did not answer or refused", "check the remote-I/O module or GPIO lines"},
    {Fault::kFrameIncomplete, "frame_incomplete", "frames kept arriving incomplete (lost packets), after the retries", "check the network: packet size, cable, switch"},
    {Fault::kHardwareUnavailable, "hardware_unavailable", "a device in the config could not be opened", "see the message: it names the device and the cause"},
    {Fault::kDecodeFailed, "decode_failed", "no pixel decoded: no wafer in view, or the fringes were not seen", "check exposure and that a polished wafer is on the chuck"},
    {Fault::kReconstructionFailed, "reconstruction_failed", "the surface could not be reconstructed from the decoded data", "see the message; check the calibration"},
    {Fault::kNoPreMeasurement, "no_pre", "a post measurement found no pre measurement of the same wafer id", "measure the wafer as pre before the film, or measure as single"},
    {Fault::kCalibrationInvalid, "calibration_invalid", "the calibration is missing, corrupted or stale", "calibrate the tool, then activate the calibration"},
    {Fault::kCalibrationMismatch, "calibration_mismatch", "the calibration belongs to another camera or panel", "calibrate with this tool's camera and panel"},
    {Fault::kQualityGate, "quality_gate",
     "the measurement's quality figures (valid fraction, order errors, modulation, screen sigma, integration residual, RC change) fell "
     "outside its recipe's quality limits: it is not stored as a result",
     "the message names each figure and its limit; check the wafer, the exposure and the calibration, then measure again"},
    {Fault::kPreQualityFailed, "pre_quality_failed",
     "the post's pre measurement does not pass the post recipe's quality limits, so no stress is formed with it",
     "measure the wafer as pre again (it must pass the same limits), or measure as single"},
    {Fault::kCalibrationFitFailed, "calibration_fit_failed",
     "a calibration could not be fitted from the views: poses that do not determine it (too few, tilted about one axis only), an adjustment "
     "that is poorly determined or does not converge",
     "capture 3 or more mirror poses tilted about two axes (docs/calibration.md step 2), then fit again"},
    {Fault::kRecipeInvalid, "recipe_invalid", "the recipe has a wrong type, an unknown key or a value out of range", "fix the field the message names"},
    {Fault::kRecipeNotFound, "recipe_not_found", "no recipe of that name (or version)", "list the recipes; store the recipe first"},
    {Fault::kWaferIdInvalid, "wafer_id_invalid", "the wafer id is empty, longer than 32 characters or not printable ASCII", "send a printable id of 1 to 32 characters"},
    {Fault::kLotOrSlotInvalid, "lot_or_slot_invalid", "the lot id (16 printable characters at most) or the slot (0 .. 255) is out of range", "fix the field the message names"},
    {Fault::kBusy, "busy", "a measurement is already running", "wait for it, or abort it"},
    {Fault::kStartWhileNotReady, "start_while_not_ready", "START came while the tool was not READY (PLC)", "wait for READY before START"},
    {Fault::kMeasurementNotFound, "measurement_not_found", "no stored measurement with that id", "list the measurements"},
    {Fault::kKindInvalid, "kind_invalid", "the measurement kind is not single (0), pre (1) or post (2)", "send 0, 1 or 2"},
    {Fault::kNoRawFrames, "no_raw_frames", "the measurement to reprocess, or whose frames are asked for, is not done or kept no raw frames", "use a done measurement whose recipe had keep_raw_frames"},
    {Fault::kReferenceInvalid, "reference_invalid", "the reference sphere of a verification (radius, aperture, height) or a tolerance is out of range",
     "fix the field the message names"},
    {Fault::kStudyInvalid, "study_invalid",
     "a repeatability study's earlier members are too few or too many, not done, or not of this wafer, kind and recipe version",
     "name 1 .. 49 done measurements of the same wafer id, kind and recipe version"},
    {Fault::kCalibrationViewsInvalid, "calibration_views_invalid",
     "a calibration fit's views: unknown, not done, not captures of a capture-only recipe, of another camera or panel, or too many",
     "name 3 .. 50 done capture-only measurements of this tool (docs/recipes.md \"Capture only\")"},
    {Fault::kStoreWriteFailed, "store_write_failed", "the result could not be written; nothing stored was changed", "see the message: it names the path"},
    {Fault::kDiskFull, "disk_full", "the state directory's disk is full; nothing stored was changed", "free space or lower the quota so that old results are retired"},
    {Fault::kStoreCorrupt, "store_corrupt", "the measurement index could not be read", "restore the state directory from a backup"},
    {Fault::kAbortedByOperator, "aborted", "the measurement was aborted on request; the hardware was left safe", "start again when ready"},
    {Fault::kAbortedByShutdown, "aborted_by_shutdown", "pmdd stopped (SIGTERM) during the measurement; the hardware was left safe", "start again"},
    {Fault::kHandshakeTimeout, "handshake_timeout", "the PLC did not clear START within the configured time after DONE", "clear START after reading the results"},
    {Fault::kOutOfMemory, "out_of_memory", "the machine ran out of memory during the measurement, in whichever step (the capture's buffers, the decode, the factorization, a thread that could not start); pmdd goes on serving", "lower the grid resolution or the camera ROI"},
    {Fault::kInternal, "internal", "an error that should not happen", "report it with the log"},
    {Fault::kInterrupted, "interrupted", "pmdd stopped unexpectedly (killed, power loss) during the measurement; found at the next start, nothing of it was kept",
     "measure the wafer again"},
}};

}  // namespace

std::span<const FaultInfo> fault_table() { return kFaults; }

const FaultInfo& info(Fault f) {
  for (const auto& i : kFaults)
    if (i.fault == f) return i;
  for (const auto& i : kFaults)
    if (i.fault == Fault::kInternal) return i;
  return kFaults.front();
}

std::string errors_markdown() {
  std::string s =
      "# Error codes\n\n"
      "Generated from firmware/controller/faults.cpp (the test `Faults.DocMatchesTable`\n"
      "fails when they differ; `PMD_WRITE_ERRORS_DOC=1` rewrites this file). A\n"
      "measurement that fails carries one of these numbers: in the store, in the\n"
      "PLC's input register 1, in the API's error details. Numbers are a contract:\n"
      "they are never reused, only added.\n\n"
      "| code | name | meaning | what to do |\n|---|---|---|---|\n";
  for (const auto& i : kFaults)
    s += "| " + std::to_string(code(i.fault)) + " | `" + i.name + "` | " + i.meaning + " | " + i.action + " |\n";
  return s;
}

}  // namespace pmd::controller
