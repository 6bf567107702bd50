// Saving what the SDK fetched (a map's TIFF, a frame, a summary) the way an
// instrument's files must be saved: whole or not at all. The bytes go to a
// temporary beside `path`, are flushed to the disk (fsync) and renamed over
// `path`, and the directory is flushed, so a reader, a crash or a power cut
// never leaves a partial file under that name.
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace pmd {

// Nothing on success; else one line naming the path and the reason ("no
// space left on device", "permission denied"). The temporary is removed on
// failure. Not for concurrent writers of the same path.
std::optional<std::string> save_file_atomic(const std::string& path, std::string_view bytes);

}  // namespace pmd
