#include <arv.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <memory>
#include <mutex>

#include <nlohmann/json.hpp>

#include "hal/aravis/backend.hpp"
#include "hal/config.hpp"
#include "json/json_fields.hpp"

namespace pmd::hal::aravis {
namespace {

using std::chrono::milliseconds;

// ------------------------------------------------------------ small helpers

// GError owned for the scope of one call.
struct GErr {
  GError* e = nullptr;
  GErr() = default;
  GErr(const GErr&) = delete;
  GErr& operator=(const GErr&) = delete;
  ~GErr() {
    if (e != nullptr) g_error_free(e);
  }
  GError** out() { return &e; }
  explicit operator bool() const { return e != nullptr; }
  std::string text() const { return e != nullptr && e->message != nullptr ? e->message : "unknown error"; }
};

template <class T>
struct GObjectDeleter {
  void operator()(T* p) const {
    if (p != nullptr) g_object_unref(p);
  }
};
template <class T>
using GPtr = std::unique_ptr<T, GObjectDeleter<T>>;

std::string text_or(const char* s, const char* fallback = "") { return s != nullptr ? s : fallback; }

// The device did not answer on its control channel: on GigE Vision, after
// Aravis's own retries; that is a camera gone, not a refused value.
bool is_link_error(const GErr& err) {
  return err.e != nullptr && err.e->domain == ARV_DEVICE_ERROR &&
         (err.e->code == ARV_DEVICE_ERROR_TIMEOUT || err.e->code == ARV_DEVICE_ERROR_NOT_CONNECTED ||
          err.e->code == ARV_DEVICE_ERROR_TRANSFER_ERROR);
}

struct FormatCode {
  PixelFormat format;
  ArvPixelFormat code;
};
constexpr FormatCode kCodes[] = {
    {PixelFormat::kMono8, ARV_PIXEL_FORMAT_MONO_8},
    {PixelFormat::kMono10, ARV_PIXEL_FORMAT_MONO_10},
    {PixelFormat::kMono10Packed, ARV_PIXEL_FORMAT_MONO_10_PACKED},
    {PixelFormat::kMono10p, ArvPixelFormat{0x010A0046}},  // PFNC Mono10p (Aravis 0.8 has no name for it)
    {PixelFormat::kMono12, ARV_PIXEL_FORMAT_MONO_12},
    {PixelFormat::kMono12Packed, ARV_PIXEL_FORMAT_MONO_12_PACKED},
    {PixelFormat::kMono12p, ArvPixelFormat{0x010C0047}},  // PFNC Mono12p
    {PixelFormat::kMono16, ARV_PIXEL_FORMAT_MONO_16},
};

std::optional<PixelFormat> from_code(ArvPixelFormat code) {
  for (const auto& c : kCodes)
    if (c.code == code) return c.format;
  return std::nullopt;
}

const char* status_text(ArvBufferStatus s) {
  switch (s) {
    case ARV_BUFFER_STATUS_SUCCESS: return "success";
    case ARV_BUFFER_STATUS_CLEARED: return "cleared";
    case ARV_BUFFER_STATUS_TIMEOUT: return "timeout (the frame did not arrive in time)";
    case ARV_BUFFER_STATUS_MISSING_PACKETS: return "missing packets";
    case ARV_BUFFER_STATUS_WRONG_PACKET_ID: return "wrong packet id";
    case ARV_BUFFER_STATUS_SIZE_MISMATCH: return "size mismatch (the frame is larger than the buffer)";
    case ARV_BUFFER_STATUS_FILLING: return "still filling";
    case ARV_BUFFER_STATUS_ABORTED: return "aborted";
    default: return "unknown status";
  }
}

std::chrono::nanoseconds monotonic_now() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch());
}

// Resolves what the config calls the camera to an Aravis device id: an
// exact device id, serial number, address, or DeviceUserID (the last needs
// each camera opened, so it is tried last).
Expected<std::string> resolve_id(const std::string& wanted, const std::string& field) {
  arv_update_device_list();
  const unsigned n = arv_get_n_devices();
  std::string seen;
  for (unsigned i = 0; i < n; ++i) {
    const std::string id = text_or(arv_get_device_id(i));
    seen.append(seen.empty() ? "" : ", ").append(id);
    if (wanted == id || wanted == text_or(arv_get_device_serial_nbr(i)) || wanted == text_or(arv_get_device_address(i))) return id;
  }
  for (unsigned i = 0; i < n; ++i) {
    const std::string id = text_or(arv_get_device_id(i));
    GErr err;
    GPtr<ArvCamera> cam(arv_camera_new(id.c_str(), err.out()));
    if (!cam) continue;
    GErr e2;
    if (arv_camera_is_feature_available(cam.get(), "DeviceUserID", e2.out())) {
      GErr e3;
      const char* user = arv_camera_get_string(cam.get(), "DeviceUserID", e3.out());
      if (!e3 && user != nullptr && wanted == user) return id;
    }
  }
  return Error{ErrorCode::kNotFound, field,
               "no camera \"" + wanted + "\" (found " + std::to_string(n) + (n == 0 ? ")" : ": " + seen + ")")};
}

// ----------------------------------------------------------------- stream

// What a handed-out frame needs to give its buffer back: shared with the
// frames, so a frame that outlives the camera object is still safe.
struct StreamHold {
  std::mutex mu;
  ArvStream* stream = nullptr;  // null once the stream is gone: buffers are then freed
};

struct Options {
  std::string id;
  std::optional<int> packet_size;  // GigE: unset = negotiate
  bool packet_resend = true;
  // GigE: how long a frame with missing packets waits for their resends.
  // Aravis's default (100 ms) loses frames on a loaded host.
  milliseconds frame_retention{1000};
  std::optional<double> frame_rate_hz;  // free-running rate (AcquisitionFrameRate); unset: the camera's
  CameraSettings settings;
};

class AravisCamera final : public Camera {
 public:
  static Expected<std::unique_ptr<AravisCamera>> open(const Options& o, const std::string& field) {
    PMD_TRY_ASSIGN(const std::string id, resolve_id(o.id, jf::join(field, "id")));
    GErr err;
    GPtr<ArvCamera> cam(arv_camera_new(id.c_str(), err.out()));
    if (!cam) return Error{err.text().find("ccess") != std::string::npos ? ErrorCode::kBusy : ErrorCode::kIo, "camera " + id, "cannot open: " + err.text()};
    std::unique_ptr<AravisCamera> c(new AravisCamera(std::move(cam), id, o));
    PMD_TRY(c->read_info());
    PMD_TRY(c->configure(o.settings));
    return c;
  }

  ~AravisCamera() override {
    (void)stop();
    if (device_ != nullptr && lost_handler_ != 0) g_signal_handler_disconnect(device_, lost_handler_);
  }

  const CameraInfo& info() const override { return info_; }

  Status configure(const CameraSettings& s) override {
    if (stream_) return Error{ErrorCode::kBusy, name_, "configure while streaming: stop first"};
    if (lost_) return lost();
    if (std::find(info_.formats.begin(), info_.formats.end(), s.pixel_format) == info_.formats.end())
      return invalid(name_ + ": PixelFormat", "the camera does not offer " + std::string(to_string(s.pixel_format)));
    PMD_TRY(set_string("PixelFormat", std::string(to_string(s.pixel_format))));
    const Roi roi = s.roi.value_or(Roi{0, 0, info_.sensor.width, info_.sensor.height});
    if (roi.x + roi.width > info_.sensor.width || roi.y + roi.height > info_.sensor.height)
      return invalid(name_ + ": Width/Height/OffsetX/OffsetY", "ROI outside the " + std::to_string(info_.sensor.width) + " x " +
                                                                  std::to_string(info_.sensor.height) + " sensor");
    {
      GErr err;
      arv_camera_set_region(cam_.get(), roi.x, roi.y, roi.width, roi.height, err.out());
      if (err) return feature_error("Width/Height/OffsetX/OffsetY", err);
    }
    {
      GErr err;
      arv_camera_set_exposure_time(cam_.get(), s.exposure_us, err.out());
      if (err) return feature_error("ExposureTime", err);
    }
    if (s.gain_db) {
      GErr err;
      arv_camera_set_gain(cam_.get(), *s.gain_db, err.out());
      if (err) return feature_error("Gain", err);
    }
    if (has("TriggerSelector")) PMD_TRY(set_string("TriggerSelector", "FrameStart"));
    if (s.trigger.enabled) {
      PMD_TRY(set_string("TriggerMode", "On"));
      PMD_TRY(set_string("TriggerSource", s.trigger.source));
      PMD_TRY(set_string("TriggerActivation", s.trigger.activation));
    } else {
      PMD_TRY(set_string("TriggerMode", "Off"));
    }
    if (has("AcquisitionMode")) PMD_TRY(set_string("AcquisitionMode", "Continuous"));
    if (o_.frame_rate_hz) {
      GErr err;
      arv_camera_set_frame_rate(cam_.get(), *o_.frame_rate_hz, err.out());
      if (err) return feature_error("AcquisitionFrameRate", err);
    }
    if (arv_camera_is_gv_device(cam_.get())) {
      GErr err;
      if (o_.packet_size) arv_camera_gv_set_packet_size(cam_.get(), *o_.packet_size, err.out());
      else arv_camera_gv_auto_packet_size(cam_.get(), err.out());
      if (err) return feature_error("GevSCPSPacketSize", err);
    }
    settings_ = s;
    settings_.roi = roi;
    return Status::Ok();
  }

  Status start() override {
    if (stream_) return Status::Ok();
    if (lost_) return lost();
    GErr err;
    const guint payload = arv_camera_get_payload(cam_.get(), err.out());
    if (err) return feature_error("PayloadSize", err);
    const Roi roi = *settings_.roi;
    if (payload < row_bytes(settings_.pixel_format, roi.width) * static_cast<std::size_t>(roi.height) || payload > (1u << 30))
      return Error{ErrorCode::kFormat, name_ + ": PayloadSize", std::to_string(payload) + " bytes does not fit " + std::to_string(roi.width) + " x " +
                                                                   std::to_string(roi.height) + " " + std::string(to_string(settings_.pixel_format))};
    GErr serr;
    ArvStream* stream = arv_camera_create_stream(cam_.get(), nullptr, nullptr, serr.out());
    if (stream == nullptr) return Error{ErrorCode::kIo, name_, "cannot open a stream: " + serr.text()};
    if (ARV_IS_GV_STREAM(stream))
      g_object_set(stream, "packet-resend", o_.packet_resend ? ARV_GV_STREAM_PACKET_RESEND_ALWAYS : ARV_GV_STREAM_PACKET_RESEND_NEVER,
                   "frame-retention", static_cast<guint>(std::chrono::duration_cast<std::chrono::microseconds>(o_.frame_retention).count()),
                   nullptr);
    for (int i = 0; i < settings_.buffers; ++i) arv_stream_push_buffer(stream, arv_buffer_new(payload, nullptr));
    hold_ = std::make_shared<StreamHold>();
    hold_->stream = stream;
    stream_ = stream;
    GErr aerr;
    arv_camera_start_acquisition(cam_.get(), aerr.out());
    if (aerr) {
      (void)stop();
      return feature_error("AcquisitionStart", aerr);
    }
    return Status::Ok();
  }

  Status stop() override {
    if (!stream_) return Status::Ok();
    if (!lost_) {
      GErr err;
      arv_camera_stop_acquisition(cam_.get(), err.out());  // a lost camera cannot answer: skip, do not wait
    }
    {
      // Frames still held return their buffers to nothing: they free them.
      std::lock_guard lock(hold_->mu);
      hold_->stream = nullptr;
    }
    g_object_unref(stream_);  // stops the receiving thread, frees the queued buffers
    stream_ = nullptr;
    hold_.reset();
    return Status::Ok();
  }

  Expected<Frame> next_frame(milliseconds timeout) override {
    if (lost_) return lost();
    if (!stream_) return Error{ErrorCode::kInvalidArgument, name_, "not started"};
    const auto us = static_cast<guint64>(std::chrono::duration_cast<std::chrono::microseconds>(timeout).count());
    ArvBuffer* buf = arv_stream_timeout_pop_buffer(stream_, us);
    if (buf == nullptr) {
      // No frame: either none was triggered, or the camera is gone. Ask it
      // (one control read); the heartbeat's control-lost signal may come
      // seconds later.
      if (lost_ || !alive()) {
        lost_ = true;
        return lost();
      }
      return Error{ErrorCode::kTimeout, name_, "no frame within " + std::to_string(timeout.count()) + " ms"};
    }
    const ArvBufferStatus status = arv_buffer_get_status(buf);
    const std::uint64_t frame_id = arv_buffer_get_frame_id(buf);
    if (status != ARV_BUFFER_STATUS_SUCCESS) {
      arv_stream_push_buffer(stream_, buf);
      ++incomplete_;
      return Error{ErrorCode::kIo, name_ + ": frame " + std::to_string(frame_id), std::string("incomplete: ") + status_text(status)};
    }
    FrameInfo fi;
    fi.frame_id = frame_id;
    fi.device_timestamp_ns = arv_buffer_get_timestamp(buf);
    fi.host_timestamp = monotonic_now();
    fi.width = arv_buffer_get_image_width(buf);
    fi.height = arv_buffer_get_image_height(buf);
    const auto fmt = from_code(arv_buffer_get_image_pixel_format(buf));
    if (!fmt || fi.width <= 0 || fi.height <= 0) {
      arv_stream_push_buffer(stream_, buf);
      ++incomplete_;
      return Error{ErrorCode::kFormat, name_ + ": frame " + std::to_string(frame_id), "not a monochrome image this backend reads"};
    }
    fi.format = *fmt;
    gint x_pad = 0, y_pad = 0;
    arv_buffer_get_image_padding(buf, &x_pad, &y_pad);
    fi.stride = row_bytes(fi.format, fi.width) + static_cast<std::size_t>(std::max(0, x_pad));
    std::size_t size = 0;
    const void* data = arv_buffer_get_image_data(buf, &size);
    ++delivered_;
    auto hold = hold_;
    return Frame(fi, std::span<const std::byte>(static_cast<const std::byte*>(data), size), [hold, buf] {
      std::lock_guard lock(hold->mu);
      if (hold->stream != nullptr) arv_stream_push_buffer(hold->stream, buf);
      else g_object_unref(buf);
    });
  }

  Status software_trigger() override {
    if (lost_) return lost();
    GErr err;
    arv_camera_software_trigger(cam_.get(), err.out());
    if (is_link_error(err)) {
      lost_ = true;
      return lost();
    }
    if (err) return feature_error("TriggerSoftware", err);
    return Status::Ok();
  }

  CameraStats stats() const override {
    CameraStats s;
    s.delivered = delivered_;
    s.incomplete = incomplete_;
    if (stream_ != nullptr) {
      guint64 completed = 0, failures = 0, underruns = 0;
      arv_stream_get_statistics(stream_, &completed, &failures, &underruns);
      s.underruns = underruns;
      if (ARV_IS_GV_STREAM(stream_)) {
        s.resend_requests = arv_stream_get_info_uint64_by_name(stream_, "n_resend_requests");
        s.resent = arv_stream_get_info_uint64_by_name(stream_, "n_resent_packets");
        s.missing = arv_stream_get_info_uint64_by_name(stream_, "n_missing_packets");
      }
    }
    return s;
  }

 private:
  AravisCamera(GPtr<ArvCamera> cam, std::string id, Options o) : cam_(std::move(cam)), o_(std::move(o)), name_("camera " + id) {
    info_.id = std::move(id);
    device_ = arv_camera_get_device(cam_.get());
    lost_handler_ = g_signal_connect(device_, "control-lost", G_CALLBACK(&AravisCamera::on_control_lost), this);
  }

  // Runs on Aravis's heartbeat thread.
  static void on_control_lost(ArvDevice*, gpointer self) { static_cast<AravisCamera*>(self)->lost_ = true; }

  Error lost() const { return Error{ErrorCode::kDeviceLost, name_, "the camera no longer answers (control lost)"}; }

  bool alive() {
    GErr err;
    (void)arv_camera_get_integer(cam_.get(), "Width", err.out());
    return !is_link_error(err);
  }

  bool has(const char* feature) {
    GErr err;
    return arv_camera_is_feature_available(cam_.get(), feature, err.out()) && !err;
  }

  Error feature_error(const std::string& feature, const GErr& err) const {
    return Error{ErrorCode::kInvalidArgument, name_ + ": " + feature, err.text()};
  }

  Status set_string(const char* feature, const std::string& value) {
    if (!has(feature)) return invalid(name_ + ": " + feature, "the camera has no such feature");
    GErr err;
    arv_camera_set_string(cam_.get(), feature, value.c_str(), err.out());
    if (err) return invalid(name_ + ": " + feature, "refused \"" + value + "\": " + err.text());
    return Status::Ok();
  }

  Status read_info() {
    GErr e1, e2, e3;
    info_.vendor = text_or(arv_camera_get_vendor_name(cam_.get(), e1.out()));
    info_.model = text_or(arv_camera_get_model_name(cam_.get(), e2.out()));
    info_.serial = text_or(arv_camera_get_device_serial_number(cam_.get(), e3.out()));
    gint w = 0, h = 0;
    GErr es;
    arv_camera_get_sensor_size(cam_.get(), &w, &h, es.out());
    if (es) return feature_error("SensorWidth/SensorHeight", es);
    if (w < 1 || h < 1 || w > kMaxCameraSide || h > kMaxCameraSide)
      return Error{ErrorCode::kFormat, name_ + ": SensorWidth/SensorHeight",
                   std::to_string(w) + " x " + std::to_string(h) + " is outside 1 .. " + std::to_string(kMaxCameraSide)};
    info_.sensor = {w, h};
    guint n = 0;
    GErr ef;
    const char** names = arv_camera_dup_available_pixel_formats_as_strings(cam_.get(), &n, ef.out());
    if (ef) return feature_error("PixelFormat", ef);
    for (guint i = 0; i < n; ++i) {
      auto f = parse_pixel_format(text_or(names[i]), "");
      if (f.ok()) info_.formats.push_back(*f);
    }
    g_free(static_cast<gpointer>(names));
    if (info_.formats.empty()) return invalid(name_ + ": PixelFormat", "the camera offers no monochrome format");
    return Status::Ok();
  }

  GPtr<ArvCamera> cam_;
  Options o_;
  std::string name_;
  CameraInfo info_;
  CameraSettings settings_;
  ArvDevice* device_ = nullptr;  // owned by cam_
  gulong lost_handler_ = 0;
  ArvStream* stream_ = nullptr;
  std::shared_ptr<StreamHold> hold_;
  std::atomic<bool> lost_{false};
  std::atomic<std::uint64_t> delivered_{0}, incomplete_{0};
};

}  // namespace

void add_backends(Backends& b) {
  b.cameras["aravis"] = [](const nlohmann::json& section, const std::string& path, OpenContext&) -> Expected<std::unique_ptr<Camera>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend", "id", "interfaces", "packet_size", "packet_resend", "frame_retention_ms", "frame_rate_hz", "pixel_format", "exposure_us",
                                               "gain_db", "roi", "buffers", "trigger"}));
    Options o;
    PMD_TRY_ASSIGN(o.id, jf::string(section, "id", path));
    if (const nlohmann::json* ifs = jf::optional_member(section, "interfaces")) {
      // "Fake" is Aravis's in-process test camera; off unless asked for.
      if (!ifs->is_array()) return invalid(jf::join(path, "interfaces"), "must be an array of Aravis interface names");
      for (const auto& i : *ifs) {
        if (!i.is_string()) return invalid(jf::join(path, "interfaces"), "must be an array of Aravis interface names");
        arv_enable_interface(i.get<std::string>().c_str());
      }
    }
    if (jf::optional_member(section, "packet_size") != nullptr) {
      PMD_TRY_ASSIGN(const int ps, jf::integer(section, "packet_size", path));
      if (ps < 576 || ps > 16384) return invalid(jf::join(path, "packet_size"), "must be 576 .. 16384 bytes");
      o.packet_size = ps;
    }
    PMD_TRY_ASSIGN(o.packet_resend, jf::boolean_or(section, "packet_resend", path, true));
    PMD_TRY_ASSIGN(const int retention, jf::integer_or(section, "frame_retention_ms", path, static_cast<int>(o.frame_retention.count())));
    if (retention < 10 || retention > 60000) return invalid(jf::join(path, "frame_retention_ms"), "must be 10 .. 60000 ms");
    o.frame_retention = milliseconds(retention);
    if (jf::optional_member(section, "frame_rate_hz") != nullptr) {
      PMD_TRY_ASSIGN(const double fps, jf::number(section, "frame_rate_hz", path));
      if (!(fps > 0 && fps <= 10000)) return invalid(jf::join(path, "frame_rate_hz"), "must be > 0 and <= 10000");
      o.frame_rate_hz = fps;
    }
    PMD_TRY_ASSIGN(o.settings, parse_camera_settings(section, path));
    PMD_TRY_ASSIGN(auto cam, AravisCamera::open(o, path));
    return std::unique_ptr<Camera>(std::move(cam));
  };
}

}  // namespace pmd::hal::aravis
