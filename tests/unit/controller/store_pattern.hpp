// Result files whose every byte is a function of the measurement id, so a
// test can tell an intact result from a torn, stale or foreign one without
// keeping a copy. Shared by test_store and store_crash_helper.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "dataset/files.hpp"
#include "base/status.hpp"

namespace pmd::test {

inline std::vector<unsigned char> pattern_bytes(std::int64_t id, int file, std::size_t size) {
  std::uint64_t x = 0x9e3779b97f4a7c15ull ^ (static_cast<std::uint64_t>(id) * 1000003u + static_cast<std::uint64_t>(file));
  std::vector<unsigned char> out(size);
  for (auto& b : out) {
    x ^= x << 13;  // xorshift64
    x ^= x >> 7;
    x ^= x << 17;
    b = static_cast<unsigned char>(x >> 56);
  }
  return out;
}

// The files of a result: "f0.bin" through write_file_atomic, the others by
// plain stream writes in a subdirectory (the store must fsync those itself).
inline std::filesystem::path pattern_file(const std::filesystem::path& dir, int file) {
  // Appended, not "f" + std::string&&: that form trips GCC 12's -Wrestrict
  // false positive at -O3 (GCC bug 105329), which a plain Release build hits.
  std::string name("f");
  name.append(std::to_string(file)).append(".bin");
  return file == 0 ? dir / "f0.bin" : dir / "sub" / name;
}

inline Status write_pattern(const std::filesystem::path& dir, std::int64_t id, int files, std::size_t size) {
  std::filesystem::create_directories(dir);
  for (int f = 0; f < files; ++f) {
    const auto bytes = pattern_bytes(id, f, size);
    const auto path = pattern_file(dir, f);
    if (f == 0) {
      PMD_TRY(write_file_atomic(path, bytes));
      continue;
    }
    std::filesystem::create_directories(path.parent_path());
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    out.close();
    if (!out) return Error{ErrorCode::kIo, path.string(), "write failed"};
  }
  return Status::Ok();
}

// Empty when the directory holds exactly the pattern of `id`; else why not.
inline std::string check_pattern(const std::filesystem::path& dir, std::int64_t id, int files, std::size_t size) {
  for (int f = 0; f < files; ++f) {
    const auto path = pattern_file(dir, f);
    std::ifstream in(path, std::ios::binary);
    if (!in) return path.string() + ": missing";
    std::vector<unsigned char> got((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (got != pattern_bytes(id, f, size))
      return path.string() + ": content differs (" + std::to_string(got.size()) + " bytes)";
  }
  return {};
}

}  // namespace pmd::test
