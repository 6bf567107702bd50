// One capture sequence on the tool's hardware: interlocks, then for every
// pattern of the recipe show it, wait for the flip plus the settle time,
// fire the trigger, take the frame and check that it belongs to that
// pattern. A late, incomplete or foreign frame is retried a bounded number
// of times, then the run fails with its code; after a timeout the camera's
// acquisition is restarted first, so that the late frame cannot be taken
// for a later pattern's. The sequencer owns the stage's part too: the
// interlocks before and during the run, and the vacuum that holds the
// wafer from before the first pattern to the end. Every way out leaves
// the hardware safe: screen dark, trigger idle, camera stopped, the
// vacuum off (the wafer may leave).
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <variant>
#include <vector>

#include "controller/faults.hpp"
#include "controller/recipe.hpp"
#include "hal/config.hpp"
#include "hal/registry.hpp"
#include "metrology/core/grid.hpp"
#include "metrology/fringe/pattern.hpp"

namespace pmd::controller {

struct CapturePlan {
  std::vector<FringeFrame> frames;
  double precomp_gamma = 2.2;
  std::chrono::milliseconds settle{20};
  std::chrono::milliseconds frame_timeout{5000};
  int retries = 2;  // per pattern, after the first attempt
  // Interlock inputs that must be active before and during the run (those
  // the stage has; a stage without the input skips it).
  std::vector<std::string> interlocks{"door_closed", "wafer_present"};
  // The wafer held by the stage's "vacuum" output (a stage without it
  // skips it) and, where the stage has the input, "vacuum_ok" active
  // within this time (else 106 vacuum_not_ok).
  bool hold_wafer = true;
  std::chrono::milliseconds vacuum_timeout{3000};
  // Where each accepted frame goes, as the camera delivered it (its bytes
  // checked to hold the image), with the camera's bit depth: when set,
  // frame k is handed to it (it must return at once; the buffer is the
  // camera's until the Frame is destroyed) and Capture::images stays empty;
  // when not, the frames are converted to counts and kept in
  // Capture::images. An error it returns is the frame's: kInternal (out of
  // memory) ends the run, any other is retried as an incomplete frame.
  std::function<Status(std::size_t k, hal::Frame&& frame, int bit_depth)> on_frame;
};

struct Capture {
  std::vector<FringeFrame> shown;
  std::vector<Image<std::uint16_t>> images;  // empty when the plan has on_frame
  int bit_depth = 0;
  int retries_used = 0;
  int resyncs = 0;  // acquisitions restarted after a frame timed out (its late frame dropped)
  std::chrono::nanoseconds capture_time{0};
};

using CaptureResult = std::variant<Capture, FaultError>;
using Progress = std::function<void(std::size_t done, std::size_t total)>;

// `cancel` is polled between patterns and while waiting; a cancelled run
// is kAbortedByOperator (the caller may say shutdown instead).
CaptureResult capture(hal::Devices& devices, const CapturePlan& plan, const std::atomic<bool>& cancel, const Progress& progress);

// The interlock inputs of `plan` that the stage has, each active.
std::variant<std::monostate, FaultError> check_interlocks(hal::StageIo& stage, const std::vector<std::string>& names);

// The stage's part before the run.
//
// The wafer loaded: on the simulated tool the sample is placed in its
// world (a real stage holds what the handler put there). 199 internal when
// the simulator cannot render it.
std::optional<FaultError> load_sample(hal::Devices& devices, const hal::Sample& sample);
// The hal's name for where in its process a measurement of `kind` finds the wafer.
hal::SampleStage sample_stage(MeasurementKind kind);

// The camera set for a recipe: its exposure and gain over `base`, the
// config's camera settings (parsed once, when pmdd starts). 108 hardware
// unavailable when the camera refuses them.
std::optional<FaultError> configure_camera(hal::Devices& devices, const hal::CameraSettings& base, const Recipe& recipe);

// A recipe's fringe sequence on a panel of `mode`, with the config's
// retries and frame timeout: the plan without its on_frame.
CapturePlan capture_plan(const Recipe& recipe, const hal::DisplayMode& mode, int retries, std::chrono::milliseconds frame_timeout);

}  // namespace pmd::controller
