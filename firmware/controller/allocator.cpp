#include "controller/allocator.hpp"

#include "controller/held_blocks.hpp"

#include <malloc.h>
#include <unistd.h>

#include <cstdlib>
#include <string>

namespace pmd::controller {

namespace {

// GLIBC_TUNABLES with glibc.malloc.hugetlb=1 in front, or nothing when the
// variable names the tunable already or PMD_NO_HUGE_PAGES is set.
bool want_huge_pages(const std::string& tunables) {
  return tunables.find("glibc.malloc.hugetlb") == std::string::npos && std::getenv("PMD_NO_HUGE_PAGES") == nullptr;
}

}  // namespace

void configure_runtime(char** argv) {
  const char* set = std::getenv("GLIBC_TUNABLES");
  const std::string tunables = set != nullptr ? set : "";
  const bool huge = want_huge_pages(tunables);
  const bool omp = std::getenv("OMP_THREAD_LIMIT") == nullptr;
  if (argv != nullptr && argv[0] != nullptr && (huge || omp)) {
    // In front: Debian 12's glibc (2.36) rewrites GLIBC_TUNABLES as a
    // process starts, and its environment then shows the first tunable
    // only (/proc/<pid>/environ); ours is the one we can see applied.
    const std::string with = tunables.empty() ? "glibc.malloc.hugetlb=1" : "glibc.malloc.hugetlb=1:" + tunables;
    const bool ready = (!huge || ::setenv("GLIBC_TUNABLES", with.c_str(), 1) == 0) &&
                       (!omp || ::setenv("OMP_THREAD_LIMIT", "1", 1) == 0);
    if (ready) ::execv("/proc/self/exe", argv);
    // Still here: the exec failed. Run on as we are, the environment as it was.
    if (huge) {
      if (set != nullptr)
        (void)::setenv("GLIBC_TUNABLES", tunables.c_str(), 1);
      else
        (void)::unsetenv("GLIBC_TUNABLES");
    }
    if (omp) (void)::unsetenv("OMP_THREAD_LIMIT");
  }
  // Fixing the threshold also turns off its dynamic adjustment.
  (void)::mallopt(M_MMAP_THRESHOLD, static_cast<int>(kHeldMinBytes));
  // Opt-in (held_blocks.hpp: what a held block can starve).
  const char* reuse = std::getenv("PMD_BLOCK_REUSE");
  enable_block_reuse(reuse != nullptr && std::string(reuse) == "1");
}

}  // namespace pmd::controller
