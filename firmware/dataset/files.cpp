#include "dataset/files.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <stdio.h>  // renameat2 (glibc >= 2.28)
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <functional>
#include <sstream>
#include <thread>

namespace pmd {

namespace fs = std::filesystem;

namespace {

Error io_error(const fs::path& path, const std::string& what, int err) {
  // A full disk is its own code: a daemon tells the operator to free space,
  // and must not need to read the text to know.
  const ErrorCode code = err == ENOSPC || err == EDQUOT ? ErrorCode::kNoSpace : ErrorCode::kIo;
  return Error{code, path.string(), what + ": " + errno_text(err)};
}

// Unique per process, thread and call: two writers of the same target, in
// two processes or two threads of one daemon, never share a temporary
// (O_EXCL and mkdir refuse a name that exists, so a clash is an error,
// never a file written by two hands).
std::string temp_name(const fs::path& path, const char* kind) {
  static std::atomic<unsigned long> counter{0};
  const auto tid = std::hash<std::thread::id>{}(std::this_thread::get_id());
  return path.string() + "." + kind + "-" + std::to_string(::getpid()) + "-" + std::to_string(tid % 1000000007u) +
         "-" + std::to_string(counter.fetch_add(1, std::memory_order_relaxed));
}

Status fsync_path(const fs::path& path, int flags) {
  const int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) return io_error(path, "cannot open for fsync", errno);
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) return io_error(path, "fsync failed", err);
  return Status::Ok();
}

// Writes all of bytes to fd; false with errno set on failure.
bool write_all(int fd, std::span<const unsigned char> bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    done += static_cast<std::size_t>(n);
  }
  return true;
}

}  // namespace

Status write_file_atomic(const fs::path& path, std::span<const unsigned char> bytes) {
  const fs::path tmp = temp_name(path, "tmp");
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return io_error(path, "cannot create", errno);
  // Every path below closes fd exactly once and removes the temporary on
  // failure, whichever step failed.
  auto fail = [&](const char* what, int err) -> Status {
    ::unlink(tmp.c_str());
    return io_error(path, what, err);
  };
  if (!write_all(fd, bytes)) {
    const int err = errno;
    ::close(fd);
    return fail("write failed", err);
  }
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    return fail("fsync failed", err);
  }
  if (::close(fd) != 0) return fail("close failed", errno);
  if (::rename(tmp.c_str(), path.c_str()) != 0) return fail("rename failed", errno);
  const fs::path parent = path.has_parent_path() ? path.parent_path() : fs::path(".");
  return fsync_path(parent, O_RDONLY | O_DIRECTORY);
}

Status fsync_file(const fs::path& path) { return fsync_path(path, O_RDONLY); }

Status fsync_dir(const fs::path& dir) { return fsync_path(dir, O_RDONLY | O_DIRECTORY); }

Status make_dir_durable(const fs::path& dir) {
  std::error_code ec;
  if (fs::is_directory(dir, ec)) return Status::Ok();
  if (!fs::create_directories(dir, ec) && !fs::is_directory(dir))
    return Error{ErrorCode::kIo, dir.string(), "cannot create directory: " + ec.message()};
  return fsync_dir(dir.has_parent_path() ? dir.parent_path() : fs::path("."));
}

Status write_text_atomic(const fs::path& path, const std::string& text) {
  return write_file_atomic(path, {reinterpret_cast<const unsigned char*>(text.data()), text.size()});
}

Status write_directory_atomic(const fs::path& dir, const std::function<Status(const fs::path& tmp)>& fill) {
  std::error_code ec;
  const fs::path target = dir.has_filename() ? dir : dir.parent_path();
  const fs::path parent = target.has_parent_path() ? target.parent_path() : fs::path(".");
  // Like mkdir -p for the parents: an output path names where the result
  // goes, and missing parents are not an error of the input.
  if (!parent.empty() && !fs::is_directory(parent, ec) && !fs::create_directories(parent, ec))
    return Error{ErrorCode::kIo, target.string(), "cannot create parent directory: " + ec.message()};
  if (fs::exists(target, ec) && !fs::is_directory(target, ec))
    return Error{ErrorCode::kInvalidArgument, target.string(), "exists and is not a directory"};
  const fs::path tmp = temp_name(target, "tmp");
  if (::mkdir(tmp.c_str(), 0755) != 0) return io_error(target, "cannot create", errno);
  Status st = fill(tmp);
  if (st.ok()) st = fsync_path(tmp, O_RDONLY | O_DIRECTORY);
  if (!st.ok()) {
    fs::remove_all(tmp, ec);
    return st;
  }
  int rc = ::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, target.c_str(), RENAME_NOREPLACE);
  int err = rc == 0 ? 0 : errno;
  const bool exists = rc != 0 && fs::exists(target, ec);
  if (rc != 0 && err == EINVAL && !exists) {
    // A filesystem without renameat2 flags: with nothing to replace, a
    // plain rename is just as whole.
    rc = ::rename(tmp.c_str(), target.c_str());
    err = rc == 0 ? 0 : errno;
  }
  if (rc == 0) {
    // There was no directory at target: the new one simply takes the name.
  } else if (exists && (err == EEXIST || err == ENOTEMPTY || err == EINVAL)) {
    // Swap the two in one step, so that target always names a complete
    // result (the old one, then the new one); the old one, now at tmp, is
    // removed after.
    if (::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, target.c_str(), RENAME_EXCHANGE) != 0) {
      err = errno;
      fs::remove_all(tmp, ec);
      // EINVAL: the filesystem cannot exchange; replacing there would leave
      // a moment without a result, so the old one stays and we say why.
      return io_error(target,
                      err == EINVAL ? "cannot replace existing directory atomically on this filesystem (no "
                                      "renameat2 RENAME_EXCHANGE); remove it or write elsewhere"
                                    : "cannot replace existing directory",
                      err);
    }
    fs::remove_all(tmp, ec);
  } else {
    fs::remove_all(tmp, ec);
    return io_error(target, "cannot rename into place", err);
  }
  return fsync_path(parent.empty() ? fs::path(".") : parent, O_RDONLY | O_DIRECTORY);
}


}  // namespace pmd
