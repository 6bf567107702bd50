#include "pmd/files.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>

namespace pmd {
namespace {

std::string failure(const std::string& path, const char* step, int err) {
  return path + ": " + step + ": " + std::strerror(err);
}

// write(2) until every byte is out (a short write is not an error).
bool write_all(int fd, std::string_view bytes) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    bytes.remove_prefix(static_cast<std::size_t>(n));
  }
  return true;
}

}  // namespace

std::optional<std::string> save_file_atomic(const std::string& path, std::string_view bytes) {
  namespace fs = std::filesystem;
  static std::atomic<unsigned> serial{0};
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const fs::path tmp = dir / ("." + target.filename().string() + ".part-" + std::to_string(::getpid()) + "-" + std::to_string(serial++));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return failure(path, "create", errno);
  int err = 0;
  const char* step = nullptr;
  if (!write_all(fd, bytes)) {
    err = errno;
    step = "write";
  } else if (::fsync(fd) != 0) {
    err = errno;
    step = "fsync";
  }
  if (::close(fd) != 0 && step == nullptr) {
    err = errno;
    step = "close";
  }
  if (step == nullptr && ::rename(tmp.c_str(), target.c_str()) != 0) {
    err = errno;
    step = "rename";
  }
  if (step != nullptr) {
    ::unlink(tmp.c_str());
    return failure(path, step, err);
  }
  // The rename is durable once the directory is.
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    const bool synced = ::fsync(dfd) == 0;
    err = errno;
    ::close(dfd);
    if (!synced) return failure(dir.string(), "fsync", err);
  }
  return std::nullopt;
}

}  // namespace pmd
