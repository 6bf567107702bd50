// The camera: configured while stopped, then started; frames arrive from a
// bounded pool of buffers (hal/frame.hpp). A frame that is incomplete or
// lost in transport is reported as an error with its frame id, never passed
// on as data.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "hal/frame.hpp"
#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd::hal {

struct Roi {
  int x = 0, y = 0, width = 0, height = 0;
};

struct TriggerSettings {
  bool enabled = true;                    // false: free-running (TriggerMode Off)
  std::string source = "Line0";           // GenICam TriggerSource: Line0.., Software
  std::string activation = "RisingEdge";  // GenICam TriggerActivation
};

struct CameraSettings {
  PixelFormat pixel_format = PixelFormat::kMono8;
  double exposure_us = 10000;
  std::optional<double> gain_db;  // unset: leave the camera's gain as it is
  std::optional<Roi> roi;         // unset: the whole sensor
  TriggerSettings trigger;
  int buffers = 8;                // frames the pool holds (bounded: limits below)
};

inline constexpr int kMaxCameraBuffers = 64;
inline constexpr int kMaxCameraSide = 16384;  // pixels; larger sensors are refused before a buffer is allocated

struct CameraInfo {
  std::string id;      // what open() was given resolves to: "Vendor-Model-Serial" or the device's id
  std::string vendor, model, serial;
  ImageSize sensor;
  std::vector<PixelFormat> formats;  // the monochrome formats the camera offers
};

struct CameraStats {
  std::uint64_t delivered = 0;   // complete frames handed out
  std::uint64_t incomplete = 0;  // frames with missing or bad data, reported as errors
  std::uint64_t underruns = 0;   // frames the camera sent while every buffer was held
  std::uint64_t resend_requests = 0;  // packets asked for again (GigE Vision)
  std::uint64_t resent = 0;      // packets recovered by resend (GigE Vision)
  std::uint64_t missing = 0;     // packets never recovered
};

class Camera {
 public:
  virtual ~Camera() = default;

  virtual const CameraInfo& info() const = 0;
  // Applies the settings; only while stopped. A feature the camera lacks or
  // a value it refuses is an error naming the GenICam feature.
  virtual Status configure(const CameraSettings& settings) = 0;
  virtual Status start() = 0;
  virtual Status stop() = 0;  // harmless when stopped
  // The next frame. Errors: none within `timeout` (kTimeout); the frame
  // came incomplete (kIo, field names the frame id); the device went away
  // (kDeviceLost: every later call fails the same way).
  virtual Expected<Frame> next_frame(std::chrono::milliseconds timeout) = 0;
  // The TriggerSoftware command (TriggerSource Software).
  virtual Status software_trigger() = 0;
  virtual CameraStats stats() const = 0;
};

}  // namespace pmd::hal
