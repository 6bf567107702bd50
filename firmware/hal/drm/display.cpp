#include <fcntl.h>
#include <poll.h>
#include <sys/mman.h>
#include <unistd.h>
#include <xf86drm.h>
#include <xf86drmMode.h>
#include <drm_fourcc.h>

#include <cerrno>
#include <cstring>
#include <memory>

#include <nlohmann/json.hpp>

#include "hal/config.hpp"
#include "hal/drm/backend.hpp"
#include "json/json_fields.hpp"

namespace pmd::hal::drm {
namespace {

using std::chrono::milliseconds;

std::string connector_name(const drmModeConnector* c) {
  const char* type = drmModeGetConnectorTypeName(c->connector_type);
  return std::string(type != nullptr ? type : "Unknown") + "-" + std::to_string(c->connector_type_id);
}

DisplayMode to_mode(const drmModeModeInfo& m) {
  DisplayMode d;
  d.width = m.hdisplay;
  d.height = m.vdisplay;
  d.refresh_hz = m.htotal != 0 && m.vtotal != 0 ? m.clock * 1000.0 / (static_cast<double>(m.htotal) * m.vtotal) : m.vrefresh;
  d.preferred = (m.type & DRM_MODE_TYPE_PREFERRED) != 0;
  d.name = std::to_string(m.hdisplay) + "x" + std::to_string(m.vdisplay);
  return d;
}

struct Options {
  std::string device = "/dev/dri/card0";
  std::string connector;  // empty: the first connected one
  std::string mode;       // "1920x1080" or "1920x1080@60"; empty: preferred
};

// A dumb buffer: XRGB8888, mapped, with its framebuffer id.
struct DumbBuffer {
  std::uint32_t handle = 0, pitch = 0, fb = 0;
  std::uint64_t size = 0;
  std::uint8_t* map = nullptr;
};

class DrmDisplay final : public Display {
 public:
  static Expected<std::unique_ptr<DrmDisplay>> open(const Options& o) {
    std::unique_ptr<DrmDisplay> d(new DrmDisplay(o));
    PMD_TRY(d->init());
    return d;
  }

  ~DrmDisplay() override {
    (void)restore();
    for (auto& b : buffers_) destroy(b);
    if (fd_ >= 0) ::close(fd_);
  }

  std::vector<DisplayOutput> outputs() const override { return outputs_; }
  DisplayMode mode() const override { return to_mode(mode_); }

  Expected<Flip> show(const GreyView& p, milliseconds timeout) override {
    if (p.width != mode_.hdisplay || p.height != mode_.vdisplay)
      return invalid("pattern", std::to_string(p.width) + " x " + std::to_string(p.height) + " does not fill the " + to_mode(mode_).name + " mode of " + name_);
    if (p.data == nullptr || p.stride < static_cast<std::size_t>(p.width)) return invalid("pattern", "no pixels or a stride shorter than a row");
    DumbBuffer& b = buffers_[back_];
    for (int y = 0; y < p.height; ++y) {
      const std::uint8_t* src = p.data + static_cast<std::size_t>(y) * p.stride;
      auto* dst = reinterpret_cast<std::uint32_t*>(b.map + static_cast<std::size_t>(y) * b.pitch);
      for (int x = 0; x < p.width; ++x) dst[x] = 0x010101u * src[x];  // grey in X, R, G, B
    }
    return flip(timeout);
  }

  Status dark(milliseconds timeout) override {
    DumbBuffer& b = buffers_[back_];
    std::memset(b.map, 0, b.size);
    auto f = flip(timeout);
    return f.ok() ? Status::Ok() : Status(f.error());
  }

  // The framebuffer the CRTC scans out now, as the kernel has it (updated
  // when a flip completes), read from its mapping: one of the two buffers
  // of this display, or none (dark). Another's framebuffer (the console,
  // once restored) is not read.
  Expected<PanelImage> scanned_out() const override {
    std::unique_ptr<drmModeCrtc, decltype(&drmModeFreeCrtc)> crtc(drmModeGetCrtc(fd_, crtc_), &drmModeFreeCrtc);
    if (!crtc) return Error{ErrorCode::kIo, name_, "cannot read the display controller's state: " + errno_text(errno)};
    PanelImage out;
    if (crtc->buffer_id == 0) return out;
    const DumbBuffer* b = nullptr;
    for (const DumbBuffer& d : buffers_)
      if (d.fb == crtc->buffer_id) b = &d;
    if (b == nullptr) return Error{ErrorCode::kInvalidArgument, name_, "the panel shows a framebuffer that is not pmdd's"};
    out.width = mode_.hdisplay;
    out.height = mode_.vdisplay;
    out.grey.resize(static_cast<std::size_t>(out.width) * static_cast<std::size_t>(out.height));
    bool lit = false;
    for (int y = 0; y < out.height; ++y) {
      const auto* src = reinterpret_cast<const std::uint32_t*>(b->map + static_cast<std::size_t>(y) * b->pitch);
      std::uint8_t* dst = out.grey.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(out.width);
      for (int x = 0; x < out.width; ++x) {
        const std::uint32_t p = src[x];  // XRGB8888: the mean of R, G, B (all equal for pmdd's patterns)
        dst[x] = static_cast<std::uint8_t>((((p >> 16) & 0xffu) + ((p >> 8) & 0xffu) + (p & 0xffu)) / 3u);
        lit = lit || dst[x] != 0;
      }
    }
    if (!lit) out.grey.clear();
    return out;
  }

  Status restore() override {
    if (saved_ == nullptr) return Status::Ok();
    std::unique_ptr<drmModeCrtc, decltype(&drmModeFreeCrtc)> saved(saved_, &drmModeFreeCrtc);
    saved_ = nullptr;
    const int r = saved->mode_valid ? drmModeSetCrtc(fd_, saved->crtc_id, saved->buffer_id, saved->x, saved->y, &connector_, 1, &saved->mode)
                                    : drmModeSetCrtc(fd_, crtc_, 0, 0, 0, nullptr, 0, nullptr);
    if (r != 0) return Error{ErrorCode::kIo, name_, "cannot restore the original mode: " + errno_text(errno)};
    return Status::Ok();
  }

 private:
  explicit DrmDisplay(Options o) : o_(std::move(o)), name_("display " + o_.device) {}

  Status init() {
    fd_ = ::open(o_.device.c_str(), O_RDWR | O_CLOEXEC);
    if (fd_ < 0) {
      const int err = errno;
      return Error{err == ENOENT ? ErrorCode::kNotFound : ErrorCode::kIo, name_, "cannot open: " + errno_text(err)};
    }
    // The first opener of a card becomes master; otherwise ask for it.
    if (!drmIsMaster(fd_) && drmSetMaster(fd_) != 0)
      return Error{ErrorCode::kBusy, name_, "another process holds DRM master (a display server or a second pmdd?): " + errno_text(errno)};
    std::uint64_t dumb = 0;
    if (drmGetCap(fd_, DRM_CAP_DUMB_BUFFER, &dumb) != 0 || dumb == 0) return Error{ErrorCode::kIo, name_, "the driver has no dumb buffers"};
    std::uint64_t mono = 0;
    monotonic_ = drmGetCap(fd_, DRM_CAP_TIMESTAMP_MONOTONIC, &mono) == 0 && mono != 0;
    PMD_TRY(pick_output());
    for (auto& b : buffers_) PMD_TRY(create(b));
    saved_ = drmModeGetCrtc(fd_, crtc_);
    // First modeset with a black buffer; later patterns flip.
    std::memset(buffers_[0].map, 0, buffers_[0].size);
    if (drmModeSetCrtc(fd_, crtc_, buffers_[0].fb, 0, 0, &connector_, 1, &mode_) != 0)
      return Error{ErrorCode::kIo, name_, "cannot set mode " + to_mode(mode_).name + " on " + connector_label_ + ": " + errno_text(errno)};
    back_ = 1;
    return Status::Ok();
  }

  Status pick_output() {
    std::unique_ptr<drmModeRes, decltype(&drmModeFreeResources)> res(drmModeGetResources(fd_), &drmModeFreeResources);
    if (!res) return Error{ErrorCode::kIo, name_, "not a KMS device: " + errno_text(errno)};
    std::string names;
    bool found = false;
    for (int i = 0; i < res->count_connectors; ++i) {
      std::unique_ptr<drmModeConnector, decltype(&drmModeFreeConnector)> c(drmModeGetConnector(fd_, res->connectors[i]), &drmModeFreeConnector);
      if (!c) continue;
      DisplayOutput out;
      out.name = connector_name(c.get());
      out.connected = c->connection == DRM_MODE_CONNECTED;
      for (int m = 0; m < c->count_modes; ++m) out.modes.push_back(to_mode(c->modes[m]));
      outputs_.push_back(out);
      names.append(names.empty() ? "" : ", ").append(out.name).append(out.connected ? "" : " (disconnected)");
      const bool wanted = o_.connector.empty() ? out.connected && !found : out.name == o_.connector;
      if (!wanted || found) continue;
      if (!out.connected || c->count_modes == 0) return Error{ErrorCode::kNotFound, name_ + ": " + out.name, "nothing is connected"};
      PMD_TRY(pick_mode(c.get()));
      PMD_TRY(pick_crtc(res.get(), c.get()));
      connector_ = c->connector_id;
      connector_label_ = out.name;
      found = true;
    }
    if (!found)
      return Error{ErrorCode::kNotFound, name_, (o_.connector.empty() ? std::string("no connected output") : "no connector " + o_.connector) +
                                                    " (found: " + (names.empty() ? "none" : names) + ")"};
    return Status::Ok();
  }

  Status pick_mode(const drmModeConnector* c) {
    const drmModeModeInfo* pick = nullptr;
    for (int m = 0; m < c->count_modes && pick == nullptr; ++m) {
      const drmModeModeInfo& mi = c->modes[m];
      const DisplayMode d = to_mode(mi);
      if (o_.mode.empty()) {
        if (d.preferred) pick = &mi;
      } else if (o_.mode == d.name || o_.mode == d.name + "@" + std::to_string(static_cast<int>(d.refresh_hz + 0.5))) {
        pick = &mi;
      }
    }
    if (pick == nullptr && o_.mode.empty()) pick = &c->modes[0];
    if (pick == nullptr) {
      std::string modes;
      for (int m = 0; m < c->count_modes && m < 12; ++m) modes.append(modes.empty() ? "" : ", ").append(to_mode(c->modes[m]).name);
      return invalid("mode", "\"" + o_.mode + "\" is not a mode of " + connector_name(c) + " (" + modes + ", ...)");
    }
    mode_ = *pick;
    return Status::Ok();
  }

  Status pick_crtc(const drmModeRes* res, const drmModeConnector* c) {
    for (int e = 0; e < c->count_encoders; ++e) {
      std::unique_ptr<drmModeEncoder, decltype(&drmModeFreeEncoder)> enc(drmModeGetEncoder(fd_, c->encoders[e]), &drmModeFreeEncoder);
      if (!enc) continue;
      if (enc->crtc_id != 0 && c->encoder_id == enc->encoder_id) {
        crtc_ = enc->crtc_id;
        return Status::Ok();
      }
      for (int i = 0; i < res->count_crtcs; ++i)
        if ((enc->possible_crtcs & (1u << i)) != 0) {
          crtc_ = res->crtcs[i];
          return Status::Ok();
        }
    }
    return Error{ErrorCode::kNotFound, name_ + ": " + connector_name(c), "no display controller (CRTC) can drive it"};
  }

  Status create(DumbBuffer& b) {
    drm_mode_create_dumb create{};
    create.width = mode_.hdisplay;
    create.height = mode_.vdisplay;
    create.bpp = 32;
    if (drmIoctl(fd_, DRM_IOCTL_MODE_CREATE_DUMB, &create) != 0) return Error{ErrorCode::kIo, name_, "cannot create a buffer: " + errno_text(errno)};
    b.handle = create.handle;
    b.pitch = create.pitch;
    b.size = create.size;
    const std::uint32_t handles[4] = {b.handle, 0, 0, 0}, pitches[4] = {b.pitch, 0, 0, 0}, offsets[4] = {0, 0, 0, 0};
    if (drmModeAddFB2(fd_, mode_.hdisplay, mode_.vdisplay, DRM_FORMAT_XRGB8888, handles, pitches, offsets, &b.fb, 0) != 0)
      return Error{ErrorCode::kIo, name_, "cannot add a framebuffer: " + errno_text(errno)};
    drm_mode_map_dumb map{};
    map.handle = b.handle;
    if (drmIoctl(fd_, DRM_IOCTL_MODE_MAP_DUMB, &map) != 0) return Error{ErrorCode::kIo, name_, "cannot map a buffer: " + errno_text(errno)};
    void* p = mmap(nullptr, b.size, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, static_cast<off_t>(map.offset));
    if (p == MAP_FAILED) return Error{ErrorCode::kIo, name_, "cannot map a buffer: " + errno_text(errno)};
    b.map = static_cast<std::uint8_t*>(p);
    return Status::Ok();
  }

  void destroy(DumbBuffer& b) {
    if (b.map != nullptr) munmap(b.map, b.size);
    if (b.fb != 0) drmModeRmFB(fd_, b.fb);
    if (b.handle != 0) {
      drm_mode_destroy_dumb d{};
      d.handle = b.handle;
      drmIoctl(fd_, DRM_IOCTL_MODE_DESTROY_DUMB, &d);
    }
    b = {};
  }

  struct FlipState {
    bool done = false;
    unsigned sequence = 0;
    std::chrono::nanoseconds time{0};
  };

  static void on_flip(int, unsigned sequence, unsigned sec, unsigned usec, void* data) {
    auto* s = static_cast<FlipState*>(data);
    s->done = true;
    s->sequence = sequence;
    s->time = std::chrono::seconds(sec) + std::chrono::microseconds(usec);
  }

  // Queues the back buffer and waits for the page-flip event: the moment
  // the panel starts scanning it out.
  Expected<Flip> flip(milliseconds timeout) {
    FlipState st;
    if (drmModePageFlip(fd_, crtc_, buffers_[back_].fb, DRM_MODE_PAGE_FLIP_EVENT, &st) != 0)
      return Error{errno == EBUSY ? ErrorCode::kBusy : ErrorCode::kIo, name_, "page flip refused: " + errno_text(errno)};
    drmEventContext ev{};
    ev.version = 2;
    ev.page_flip_handler = &DrmDisplay::on_flip;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (!st.done) {
      const auto left = std::chrono::duration_cast<milliseconds>(deadline - std::chrono::steady_clock::now()).count();
      if (left <= 0) return Error{ErrorCode::kTimeout, name_, "no page-flip event within " + std::to_string(timeout.count()) + " ms"};
      pollfd pfd{fd_, POLLIN, 0};
      const int r = ::poll(&pfd, 1, static_cast<int>(left));
      if (r < 0 && errno != EINTR) return Error{ErrorCode::kIo, name_, "waiting for the flip: " + errno_text(errno)};
      if (r > 0 && drmHandleEvent(fd_, &ev) != 0) return Error{ErrorCode::kIo, name_, "reading the flip event: " + errno_text(errno)};
    }
    back_ ^= 1;
    Flip f;
    f.sequence = ++shown_;
    // The event's time is CLOCK_MONOTONIC when the driver says so (every
    // atomic driver does); otherwise the time it arrived stands in.
    f.vblank = monotonic_ ? st.time
                          : std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch());
    return f;
  }

  Options o_;
  std::string name_;
  int fd_ = -1;
  bool monotonic_ = false;
  std::vector<DisplayOutput> outputs_;
  std::uint32_t connector_ = 0, crtc_ = 0;
  std::string connector_label_;
  drmModeModeInfo mode_{};
  drmModeCrtc* saved_ = nullptr;
  DumbBuffer buffers_[2];
  int back_ = 0;
  std::uint64_t shown_ = 0;
};

}  // namespace

void add_backends(Backends& b) {
  b.displays["drm"] = [](const nlohmann::json& section, const std::string& path, OpenContext&) -> Expected<std::unique_ptr<Display>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend", "device", "connector", "mode"}));
    Options o;
    PMD_TRY_ASSIGN(o.device, jf::string_or(section, "device", path, o.device));
    PMD_TRY_ASSIGN(o.connector, jf::string_or(section, "connector", path, ""));
    PMD_TRY_ASSIGN(o.mode, jf::string_or(section, "mode", path, ""));
    auto d = DrmDisplay::open(o);
    if (!d.ok()) {
      Error e = d.error();
      if (e.field == "mode") e.field = jf::join(path, "mode");
      return e;
    }
    return std::unique_ptr<Display>(std::move(*d));
  };
}

}  // namespace pmd::hal::drm
