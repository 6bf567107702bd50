#include "controller/allocator.hpp"

#include "controller/held_blocks.hpp"

#include <malloc.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <string>

namespace pmd::controller {

namespace {

// GLIBC_TUNABLES with glibc.malloc.hugetlb=1 in front, or nothing when the
// variable names the tunable already or PMD_NO_HUGE_PAGES is set.
bool want_huge_pages(const std::string& tunables) {
  return tunables.find("glibc.malloc.hugetlb") == std::string::npos && std::getenv("PMD_NO_HUGE_PAGES") == nullptr;
}

// True when this process's cgroup (v2), or one above it, has a memory.max:
// held blocks are charged to it, and a C library's malloc beside them
// could meet the limit earlier than without them.
bool cgroup_memory_limited() {
  std::ifstream self("/proc/self/cgroup");
  std::string line, path;
  while (std::getline(self, line))
    if (line.rfind("0::", 0) == 0) path = line.substr(3);
  if (path.empty() || path[0] != '/') return false;  // no unified hierarchy
  for (;;) {
    std::ifstream max("/sys/fs/cgroup" + path + "/memory.max");
    std::string value;
    if (max >> value && value != "max") return true;
    if (path == "/") return false;
    const std::size_t slash = path.find_last_of('/');
    path = slash == 0 ? "/" : path.substr(0, slash);
  }
}

// PMD_BLOCK_REUSE=1 / 0 decides; unset: on, unless a cgroup memory limit
// applies at start. An address space limit, whenever set, stops the
// holding by itself (held_blocks.cpp).
bool want_block_reuse() {
  const char* reuse = std::getenv("PMD_BLOCK_REUSE");
  if (reuse != nullptr) return std::string(reuse) == "1";
  return !cgroup_memory_limited();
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
  enable_block_reuse(want_block_reuse());
}

}  // namespace pmd::controller
