// Durable, all-or-nothing file output (DESIGN.md "Persistence"): write to a
// temporary name in the same directory, fsync, rename. A crash or an error
// leaves either the old file or the new one, never a partial one.
#pragma once

#include <filesystem>
#include <functional>
#include <span>
#include <string>

#include "base/status.hpp"

namespace pmd {

Status write_file_atomic(const std::filesystem::path& path, std::span<const unsigned char> bytes);
Status write_text_atomic(const std::filesystem::path& path, const std::string& text);

// Builds a directory under a temporary name with `fill`, fsyncs it and
// renames it to `dir`. An existing directory is replaced by an atomic
// exchange (renameat2 RENAME_EXCHANGE): at every moment `dir` names either
// the complete old result or the complete new one, never nothing. If
// `fill` fails, nothing at `dir` changes. Temporary names are unique per
// process, thread and call, so concurrent writers never share one.
Status write_directory_atomic(const std::filesystem::path& dir,
                              const std::function<Status(const std::filesystem::path& tmp)>& fill);

// fsync of one regular file, or of a directory (a directory entry is
// durable only once its parent is fsynced). Errors kIo naming the path.
Status fsync_file(const std::filesystem::path& path);
Status fsync_dir(const std::filesystem::path& dir);

// `dir` and any missing parents created, and its entry durable (its parent
// fsynced); an existing directory is left as it is.
Status make_dir_durable(const std::filesystem::path& dir);

// Reading a whole file: read_text() in json/json_fields.hpp. The text of
// an errno value: errno_text() in base/status.hpp.

}  // namespace pmd
