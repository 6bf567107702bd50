// Large blocks held for reuse instead of going back to the system at once
// (docs/decisions.md "Memory", "Held blocks"). Under pmdd's allocator
// policy (allocator.hpp) every block of 1 MiB or more is a mapping of its
// own, and each fresh one costs the kernel's clearing of its pages and a
// fault per page on first touch: a 300 mm processing at 0.5 mm maps about
// 140 MB of such blocks, about half of them intermediate, and a warm
// one spent about a tenth of its time in those faults (docs/decisions.md
// "Memory"). With reuse on, pmd's replacement of the global operator
// new / delete keeps a freed block of 1 MiB or more (up to kMaxHeldBlocks,
// kMaxHeldBytes) and hands it to the next allocation of its size (the
// same to within kHeldSlack bytes).
//
// For those blocks the peak does not rise: an allocation that finds no
// held block of its size first frees every held block, then maps a new
// one, so memory grows only when nothing is held, as it would without
// reuse; a reuse takes memory that is resident already. What changes is
// the time a freed block stays resident: until the next allocation that
// misses, or release_held_blocks() (pmdd's worker calls it when it has
// been idle for a while).
//
// The peak argument holds for the blocks that come through operator new.
// Memory that others take meanwhile does not free a held block: C
// libraries' malloc (CHOLMOD's factor), abseil's mmap (gRPC's). Under an
// address space limit that is a failure: pmdd_faults' out-of-memory run
// (a prlimit on a running pmdd), once in three whole-suite runs, had a
// measurement fail for memory and abseil's allocator then abort on its
// mmap, most likely for the blocks that measurement had freed, held. So
// nothing is held while RLIMIT_AS or RLIMIT_DATA is finite: each large
// allocation and free reads the limits, and finding one frees every held
// block. configure_runtime leaves reuse off under a cgroup memory limit
// (docs/decisions.md "Memory", "Held blocks"). Compiled out under
// AddressSanitizer, whose use-after-free checks a held block would hide.
#pragma once

#include <cstddef>

namespace pmd::controller {

inline constexpr std::size_t kHeldMinBytes = std::size_t{1} << 20;  // the mmap threshold configure_runtime sets
inline constexpr std::size_t kHeldSlack = std::size_t{64} << 10;
inline constexpr std::size_t kMaxHeldBlocks = 64;
inline constexpr std::size_t kMaxHeldBytes = std::size_t{512} << 20;

void enable_block_reuse(bool on);
bool block_reuse_enabled();
bool block_reuse_built();  // false under AddressSanitizer: enabling it does nothing

// Frees every held block (thread-safe).
void release_held_blocks();

// What is held now: blocks and their usable bytes.
struct HeldBlocks {
  std::size_t blocks = 0;
  std::size_t bytes = 0;
};
HeldBlocks held_blocks();

}  // namespace pmd::controller
