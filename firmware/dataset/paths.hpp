// Paths named inside our files (dataset frames, result maps) are relative
// to the file's directory and must stay inside it: a dataset must not make
// the reader open /etc/shadow or ../../other-run/frame.png.
#pragma once

#include <string>

#include "base/status.hpp"

namespace pmd {

// Ok if `file` is a non-empty relative path that, taken lexically, stays
// inside its directory (a ".." that comes back, "a/../b", is fine; an
// absolute path, a root name or a ".." that climbs out is not). The error
// names `field`; `directory` says which directory ("dataset", "result").
Status check_inside_directory(const std::string& file, const std::string& field, const std::string& directory);

}  // namespace pmd
