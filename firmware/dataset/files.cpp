#include "dataset/files.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

namespace pmd {

namespace fs = std::filesystem;

namespace {

Error io_error(const fs::path& path, const std::string& what) {
  return Error{ErrorCode::kIo, path.string(), what + ": " + std::strerror(errno)};
}

std::string temp_name(const fs::path& path) {
  return path.string() + ".tmp-" + std::to_string(::getpid());
}

Status fsync_path(const fs::path& path, int flags) {
  const int fd = ::open(path.c_str(), flags);
  if (fd < 0) return io_error(path, "cannot open for fsync");
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return io_error(path, "fsync failed");
  return Status::Ok();
}

}  // namespace

Status write_file_atomic(const fs::path& path, std::span<const unsigned char> bytes) {
  const fs::path tmp = temp_name(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return io_error(path, "cannot create");
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      Error e = io_error(path, "write failed");
      ::close(fd);
      ::unlink(tmp.c_str());
      return e;
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    Error e = io_error(path, "fsync/close failed");
    ::unlink(tmp.c_str());
    return e;
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    Error e = io_error(path, "rename failed");
    ::unlink(tmp.c_str());
    return e;
  }
  const fs::path parent = path.has_parent_path() ? path.parent_path() : fs::path(".");
  return fsync_path(parent, O_RDONLY | O_DIRECTORY);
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
  const fs::path tmp = temp_name(target);
  fs::remove_all(tmp, ec);
  if (!fs::create_directory(tmp, ec)) return Error{ErrorCode::kIo, target.string(), "cannot create: " + ec.message()};
  Status st = fill(tmp);
  if (st.ok()) st = fsync_path(tmp, O_RDONLY | O_DIRECTORY);
  if (!st.ok()) {
    fs::remove_all(tmp, ec);
    return st;
  }
  // Swap in: the old directory (if any) is moved aside first and removed
  // only after the new one has its name.
  const fs::path old = target.string() + ".old-" + std::to_string(::getpid());
  const bool had_old = fs::exists(target, ec);
  if (had_old) {
    fs::rename(target, old, ec);
    if (ec) {
      fs::remove_all(tmp, ec);
      return Error{ErrorCode::kIo, target.string(), "cannot replace existing directory"};
    }
  }
  fs::rename(tmp, target, ec);
  if (ec) {
    if (had_old) fs::rename(old, target, ec);
    fs::remove_all(tmp, ec);
    return Error{ErrorCode::kIo, target.string(), "cannot rename into place"};
  }
  if (had_old) fs::remove_all(old, ec);
  return fsync_path(parent.empty() ? fs::path(".") : parent, O_RDONLY | O_DIRECTORY);
}

Expected<std::string> read_text(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return Error{ErrorCode::kNotFound, path.string(), "no such file"};
  if (fs::is_directory(path, ec)) return Error{ErrorCode::kInvalidArgument, path.string(), "is a directory, not a file"};
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{ErrorCode::kIo, path.string(), "cannot open for reading"};
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace pmd
