#include "controller/held_blocks.hpp"

#include <malloc.h>
#include <sys/resource.h>

#include <atomic>
#include <cstdlib>
#include <mutex>
#include <new>

#if defined(__SANITIZE_ADDRESS__)
#define PMD_HELD_BLOCKS 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define PMD_HELD_BLOCKS 0
#endif
#endif
#ifndef PMD_HELD_BLOCKS
#define PMD_HELD_BLOCKS 1
#endif

namespace pmd::controller {

namespace {

// Constant-initialized: operator new runs before any constructor.
std::atomic<bool> g_reuse{false};
std::mutex g_mu;
void* g_block[kMaxHeldBlocks] = {};
std::size_t g_usable[kMaxHeldBlocks] = {};
std::size_t g_count = 0;
std::size_t g_bytes = 0;

// Empties the list under the lock, frees outside it.
void free_all_held() {
  void* out[kMaxHeldBlocks];
  std::size_t n = 0;
  {
    std::lock_guard lock(g_mu);
    n = g_count;
    for (std::size_t k = 0; k < n; ++k) out[k] = g_block[k];
    g_count = 0;
    g_bytes = 0;
  }
  for (std::size_t k = 0; k < n; ++k) std::free(out[k]);
}

// An address space limit (RLIMIT_AS, or RLIMIT_DATA, which counts
// private mappings) makes a held block a failure waiting: memory that C
// malloc or abseil's mmap ask for meanwhile cannot free it. The limit can
// be set from outside at any time (prlimit), so it is read at each large
// allocation and free: one system call beside a mapping's or unmapping's.
bool address_space_limited() {
  rlimit as{}, data{};
  return (::getrlimit(RLIMIT_AS, &as) == 0 && as.rlim_cur != RLIM_INFINITY) ||
         (::getrlimit(RLIMIT_DATA, &data) == 0 && data.rlim_cur != RLIM_INFINITY);
}

// The held block that fits n best, taken off the list; none, or under an
// address space limit: every held block is freed (so that the new mapping
// is made with nothing held) and nullptr returned.
[[maybe_unused]] void* take(std::size_t n) {
  if (!address_space_limited()) {
    std::lock_guard lock(g_mu);
    std::size_t best = g_count;
    for (std::size_t k = 0; k < g_count; ++k)
      if (g_usable[k] >= n && g_usable[k] - n <= kHeldSlack && (best == g_count || g_usable[k] < g_usable[best])) best = k;
    if (best != g_count) {
      void* p = g_block[best];
      g_bytes -= g_usable[best];
      --g_count;
      g_block[best] = g_block[g_count];
      g_usable[best] = g_usable[g_count];
      return p;
    }
  }
  free_all_held();
  return nullptr;
}

// Keeps p if it is large and there is room and no address space limit
// (which frees every held block); false: the caller frees it.
[[maybe_unused]] bool hold(void* p) {
  const std::size_t usable = ::malloc_usable_size(p);
  if (usable < kHeldMinBytes) return false;
  if (address_space_limited()) {
    free_all_held();
    return false;
  }
  std::lock_guard lock(g_mu);
  if (g_count == kMaxHeldBlocks || g_bytes + usable > kMaxHeldBytes) return false;
  g_block[g_count] = p;
  g_usable[g_count] = usable;
  ++g_count;
  g_bytes += usable;
  return true;
}

}  // namespace

void enable_block_reuse(bool on) {
  if (!PMD_HELD_BLOCKS) return;
  g_reuse.store(on, std::memory_order_relaxed);
  if (!on) free_all_held();
}

bool block_reuse_enabled() { return g_reuse.load(std::memory_order_relaxed); }

bool block_reuse_built() { return PMD_HELD_BLOCKS != 0; }

void release_held_blocks() { free_all_held(); }

HeldBlocks held_blocks() {
  std::lock_guard lock(g_mu);
  return {g_count, g_bytes};
}

}  // namespace pmd::controller

#if PMD_HELD_BLOCKS
// The replaceable global forms that every other form (arrays, nothrow,
// sized) reaches in libstdc++; the aligned forms keep the library's own
// aligned_alloc / free, and are never held.
void* operator new(std::size_t n) {
  if (n >= pmd::controller::kHeldMinBytes && pmd::controller::g_reuse.load(std::memory_order_relaxed))
    if (void* p = pmd::controller::take(n)) return p;
  for (;;) {
    if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) throw std::bad_alloc();
    handler();
  }
}

void operator delete(void* p) noexcept {
  if (p == nullptr) return;
  if (pmd::controller::g_reuse.load(std::memory_order_relaxed) && pmd::controller::hold(p)) return;
  std::free(p);
}

// A block asked for as less than half the threshold is never held.
void operator delete(void* p, std::size_t n) noexcept {
  if (n < pmd::controller::kHeldMinBytes / 2) {
    std::free(p);
    return;
  }
  operator delete(p);
}
#endif
