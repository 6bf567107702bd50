// Durable, all-or-nothing file output (DESIGN.md "Persistence"): write to a
// temporary name in the same directory, fsync, rename. A crash or an error
// leaves either the old file or the new one, never a partial one.
#pragma once

#include <filesystem>
#include <functional>
#include <span>
#include <string>

#include "metrology/core/status.hpp"

namespace pmd {

Status write_file_atomic(const std::filesystem::path& path, std::span<const unsigned char> bytes);
Status write_text_atomic(const std::filesystem::path& path, const std::string& text);

// Builds a directory under a temporary name with `fill`, fsyncs it and
// renames it to `dir`, replacing an existing one only once the new one is
// complete. If `fill` fails, nothing at `dir` changes.
Status write_directory_atomic(const std::filesystem::path& dir,
                              const std::function<Status(const std::filesystem::path& tmp)>& fill);

Expected<std::string> read_text(const std::filesystem::path& path);

}  // namespace pmd
