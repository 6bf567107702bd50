// Small helpers of the hal tests in the target rig (tests/target/README.md),
// over tests/common/target_rig.hpp.
#pragma once

#include <fstream>
#include <string>

#include "target_rig.hpp"

namespace pmd::test {

inline std::string rig_env(const char* name) { return target::env(name); }

// Runs only in the rig (pmd_add_target_test registers it there); anywhere
// else the test says so and skips.
#define PMD_REQUIRE_TARGET_RIG()                                                                  \
  do {                                                                                            \
    if (!::pmd::target::in_rig())                                                                 \
      GTEST_SKIP() << "runs in the target rig only (tests/target/run.sh sets PMD_TARGET=1)";      \
  } while (0)

inline std::string read_file_text(const std::string& path) {
  std::ifstream f(path);
  std::string s;
  std::getline(f, s);
  return s;
}

inline bool write_file_text(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
  return static_cast<bool>(f);
}

}  // namespace pmd::test
