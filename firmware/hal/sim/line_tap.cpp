#include "hal/sim/line_tap.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace pmd::hal::sim {
namespace {

Status write_text(const std::string& path, const std::string& text) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_TRUNC | O_CLOEXEC);
  if (fd < 0) return Error{errno == ENOENT ? ErrorCode::kNotFound : ErrorCode::kIo, path, "cannot open: " + errno_text(errno)};
  const ssize_t n = ::write(fd, text.data(), text.size());
  const int err = errno;
  ::close(fd);
  if (n != static_cast<ssize_t>(text.size())) return Error{ErrorCode::kIo, path, "cannot write \"" + text + "\": " + errno_text(err)};
  return Status::Ok();
}

}  // namespace

Expected<std::unique_ptr<GpioLineTap>> GpioLineTap::open(const std::string& tracefs, int gpio, std::function<void()> on_rising,
                                                         std::function<void(Error)> on_error) {
  std::unique_ptr<GpioLineTap> t(new GpioLineTap());
  t->on_rising_ = std::move(on_rising);
  t->on_error_ = std::move(on_error);
  t->key_ = "gpio_value: " + std::to_string(gpio) + " set ";
  static std::atomic<int> serial{0};
  const std::string dir = tracefs + "/instances/pmd-line-" + std::to_string(::getpid()) + "-" + std::to_string(serial++);
  if (::mkdir(dir.c_str(), 0700) != 0)
    return Error{errno == ENOENT ? ErrorCode::kNotFound : ErrorCode::kIo, dir,
                 "cannot make a tracing instance (is tracefs mounted at " + tracefs + ", and is this root?): " + errno_text(errno)};
  t->instance_ = dir;  // removed by the destructor from here on
  const std::string event = dir + "/events/gpio/gpio_value";
  PMD_TRY(write_text(event + "/filter", "gpio == " + std::to_string(gpio)));
  PMD_TRY(write_text(event + "/enable", "1"));
  t->fd_ = ::open((dir + "/trace_pipe").c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (t->fd_ < 0) return Error{ErrorCode::kIo, dir + "/trace_pipe", "cannot open: " + errno_text(errno)};
  t->thread_ = std::thread([p = t.get()] { p->run(); });
  return t;
}

GpioLineTap::~GpioLineTap() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (fd_ >= 0) ::close(fd_);
  if (!instance_.empty()) {
    (void)write_text(instance_ + "/events/gpio/gpio_value/enable", "0");
    (void)::rmdir(instance_.c_str());  // an instance goes with rmdir, its files with it
  }
}

void GpioLineTap::run() {
  std::string pending;
  char buf[4096];
  bool high = false;
  while (!stop_) {
    // In slices, to see stop_: a read of trace_pipe with no event waits.
    pollfd p{fd_, POLLIN, 0};
    const int r = ::poll(&p, 1, 50);
    if (r < 0 && errno != EINTR) {
      on_error_(Error{ErrorCode::kIo, instance_ + "/trace_pipe", "poll: " + errno_text(errno)});
      return;
    }
    if (r <= 0) continue;
    const ssize_t n = ::read(fd_, buf, sizeof buf);
    if (n < 0 && errno != EAGAIN && errno != EINTR) {
      on_error_(Error{ErrorCode::kIo, instance_ + "/trace_pipe", "read: " + errno_text(errno)});
      return;
    }
    if (n <= 0) continue;
    pending.append(buf, static_cast<std::size_t>(n));
    // One event per line: "<task>-<pid> [cpu] ... <time>: gpio_value: <gpio> set <0|1>".
    for (std::size_t nl; (nl = pending.find('\n')) != std::string::npos; pending.erase(0, nl + 1)) {
      const std::size_t k = pending.find(key_);
      if (k == std::string::npos || k > nl || k + key_.size() >= nl) continue;
      const bool now = pending[k + key_.size()] == '1';
      if (now && !high) on_rising_();
      high = now;
    }
  }
}

}  // namespace pmd::hal::sim
