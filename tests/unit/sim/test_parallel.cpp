// parallel_chunks when threads cannot start: under an address-space limit
// that leaves room for one thread's stack and not for all, every chunk is
// still run once (the ones no thread took, on the caller's thread) and
// nothing terminates the process. Run in a child process, whose limit the
// test runner does not share.
#include "sim/parallel.hpp"

#include <gtest/gtest.h>
#include <pthread.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <fstream>
#include <string>
#include <thread>

namespace {

long vm_size_bytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmSize:", 0) == 0) return std::stol(line.substr(7)) * 1024;
  return -1;
}

std::size_t default_stack_bytes() {
  pthread_attr_t attr;
  std::size_t size = 0;
  if (::pthread_getattr_default_np(&attr) == 0) {
    (void)::pthread_attr_getstacksize(&attr, &size);
    ::pthread_attr_destroy(&attr);
  }
  return size;
}

// The child's verdict: 0 all chunks once with some on a thread and some
// left to the caller, 1 a chunk run twice or never, 2 every thread
// started (the limit did not bite), 3 none started.
int run_under_a_limit_for_one_thread() {
  constexpr int kThreads = 8, kN = 800;
  std::thread warm([] {});  // the first thread's own setup (its arena) before the limit
  warm.join();
  const std::size_t stack = default_stack_bytes();
  rlimit lim{};
  lim.rlim_cur = static_cast<rlim_t>(vm_size_bytes()) + static_cast<rlim_t>(stack + stack / 2);
  lim.rlim_max = RLIM_INFINITY;
  if (::setrlimit(RLIMIT_AS, &lim) != 0) return 4;
  static std::atomic<int> runs[kN];
  std::atomic<int> on_caller{0}, on_threads{0};
  const auto caller = std::this_thread::get_id();
  pmd::sim::detail::parallel_chunks(kN, kThreads, [&](int b, int e, int) {
    for (int i = b; i < e; ++i) runs[i].fetch_add(1);
    (std::this_thread::get_id() == caller ? on_caller : on_threads).fetch_add(1);
  });
  for (auto& r : runs)
    if (r.load() != 1) return 1;
  if (on_caller.load() == 0) return 2;
  if (on_threads.load() == 0) return 3;
  return 0;
}

TEST(ParallelChunks, ThreadsThatCannotStartLeaveTheirChunksToTheCaller) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "AddressSanitizer maps its shadow and thread stacks itself: an address-space limit says nothing here";
#endif
  ASSERT_GT(default_stack_bytes(), 0u);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) ::_exit(run_under_a_limit_for_one_thread());
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status)) << "the child ended on signal " << (WIFSIGNALED(status) ? WTERMSIG(status) : 0)
                                 << " (6: std::terminate, a std::thread left joinable)";
  EXPECT_EQ(WEXITSTATUS(status), 0) << "1: a chunk run twice or never; 2: the limit let every thread start; "
                                       "3: no thread started; 4: setrlimit refused";
}

TEST(ParallelChunks, EveryChunkOnceAndTheFirstExceptionRethrown) {
  std::atomic<int> sum{0};
  pmd::sim::detail::parallel_chunks(100, 4, [&](int b, int e, int) {
    for (int i = b; i < e; ++i) sum += i;
  });
  EXPECT_EQ(sum.load(), 4950);
  EXPECT_THROW(pmd::sim::detail::parallel_chunks(100, 4,
                                                 [&](int, int, int k) {
                                                   if (k == 2) throw std::runtime_error("chunk 2");
                                                 }),
               std::runtime_error);
}

}  // namespace
