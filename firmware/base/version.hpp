#pragma once
// What this build is: the one place the daemon, pmdctl, pmd-lab and the
// API's GetInfo take their version from.
#include <string>
#include <string_view>

namespace pmd {

// The project version (CMake's project(VERSION)), e.g. "0.1.0".
std::string_view version();
// The git commit the build was made from ("<12 hex digits>", with "-dirty"
// when the work tree had changes), the packager's PMD_BUILD_REVISION, or
// "unknown" for a build outside a checkout.
std::string_view build_revision();
// What `--version` prints: "pmdd 0.1.0 (revision 83c91aa0c2f1)".
std::string version_line(std::string_view program);

}  // namespace pmd
