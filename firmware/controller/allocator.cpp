#include "controller/allocator.hpp"

#include <malloc.h>
#include <unistd.h>

#include <cstdlib>
#include <string>

namespace pmd::controller {

void configure_allocator(char** argv) {
  const char* set = std::getenv("GLIBC_TUNABLES");
  const std::string tunables = set != nullptr ? set : "";
  if (argv != nullptr && argv[0] != nullptr && tunables.find("glibc.malloc.hugetlb") == std::string::npos &&
      std::getenv("PMD_NO_HUGE_PAGES") == nullptr) {
    // In front: Debian 12's glibc (2.36) rewrites GLIBC_TUNABLES as a
    // process starts, and its environment then shows the first tunable
    // only (/proc/<pid>/environ); ours is the one we can see applied.
    const std::string with = tunables.empty() ? "glibc.malloc.hugetlb=1" : "glibc.malloc.hugetlb=1:" + tunables;
    if (::setenv("GLIBC_TUNABLES", with.c_str(), 1) == 0) {
      ::execv("/proc/self/exe", argv);
      // Still here: the exec failed. Run on as we are, the environment as it was.
      if (set != nullptr)
        (void)::setenv("GLIBC_TUNABLES", tunables.c_str(), 1);
      else
        (void)::unsetenv("GLIBC_TUNABLES");
    }
  }
  // Fixing the threshold also turns off its dynamic adjustment.
  (void)::mallopt(M_MMAP_THRESHOLD, 1 << 20);
}

}  // namespace pmd::controller
