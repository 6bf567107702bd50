// What the target rig (tests/target/README.md) tells a test in the guest.
#pragma once

#include <cstdlib>
#include <fstream>
#include <string>

namespace pmd::test {

inline std::string rig_env(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr ? v : "";
}

// Runs only in the rig (pmd_add_target_test registers it there); anywhere
// else the test says so and skips.
#define PMD_REQUIRE_TARGET_RIG()                                                                  \
  do {                                                                                            \
    if (::pmd::test::rig_env("PMD_TARGET") != "1")                                                \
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
