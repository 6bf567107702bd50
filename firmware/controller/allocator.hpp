// What pmdd sets before its first thread: its memory policy and the
// OpenMP runtime's thread limit, for pmdd and for the benchmarks that time
// what it runs (tests/bench/common/bench_main.hpp). Its own small library:
// a benchmark needs it without the controller.
#pragma once

namespace pmd::controller {

// Process-wide allocator settings for a daemon that measures wafer after
// wafer (docs/decisions.md "Memory"): every block of 1 MiB or more (a
// frame, a map, a factor) is mapped on its own and goes back to the system
// when freed. glibc's default raises that threshold to the largest block
// freed so far (up to 32 MiB), after which frames come from the heap and
// its fragments stay resident (the peaks measured are in that section).
//
// Those blocks are backed by transparent huge pages (2 MiB) where the
// kernel allows them on request (THP "madvise" or "always"): a decode
// writes 48 MB of fresh maps, and in 4 KiB pages their 12 000 page faults
// cost a third of its time. glibc asks for huge pages only when its
// tunable glibc.malloc.hugetlb=1 is set, and reads GLIBC_TUNABLES once, as
// the process starts; so, given `argv`, this re-executes the program once
// (/proc/self/exe, same arguments, same process id) with the tunable added
// to the environment. Not when GLIBC_TUNABLES names glibc.malloc.hugetlb
// already (the operator's choice stands), nor when PMD_NO_HUGE_PAGES is
// set; if the exec fails the process runs on with 4 KiB pages.
//
// The same exec sets OMP_THREAD_LIMIT=1 unless the environment has it.
// Debian's CHOLMOD (SuiteSparse 5.12) runs parts of its supernodal
// factorization in OpenMP regions of a fixed 4 threads
// (CHOLMOD_OMP_NUM_THREADS, compiled in; OMP_NUM_THREADS does not change
// it), whatever the cores: on two cores the factorization of a 300 mm
// wafer took 1.48 - 1.62 s with them against 1.11 - 1.21 s without, and
// the processing is one worker's job at the bulk priority, beside the
// capture. libgomp reads the limit once, at start, which is why it goes
// with the exec (docs/decisions.md "The allocator").
//
// Then it turns on the reuse of large blocks (held_blocks.hpp) unless
// PMD_BLOCK_REUSE=0, or, with the variable unset, the process's cgroup has
// a memory limit (memory.max); PMD_BLOCK_REUSE=1 turns it on regardless.
//
// pmdd calls it first thing, before any thread starts; so do the
// benchmarks that measure what it runs (tests/bench/common/bench_main.hpp).
void configure_runtime(char** argv);

}  // namespace pmd::controller
