// The reuse of large blocks (controller/held_blocks.hpp) through the
// replaced global operator new / delete, in a process of its own.
#include <gtest/gtest.h>

#include <malloc.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <new>
#include <string>
#include <thread>
#include <vector>

#include "controller/allocator.hpp"
#include "controller/held_blocks.hpp"

namespace {

using namespace pmd::controller;

constexpr std::size_t kMiB = std::size_t{1} << 20;

// Written through, so that the compiler keeps every allocation and the
// pages are resident.
void* touched(std::size_t n) {
  void* p = ::operator new(n);
  std::memset(p, 0x5a, n);
  asm volatile("" : : "r"(p) : "memory");
  return p;
}

std::size_t resident_bytes() {
  std::ifstream statm("/proc/self/statm");
  std::size_t size = 0, resident = 0;
  statm >> size >> resident;
  return resident * static_cast<std::size_t>(::sysconf(_SC_PAGESIZE));
}

class HeldBlocksTest : public ::testing::Test {
 protected:
  void SetUp() override {
    // The sanitized build (not CI's) has no replacement to test.
    if (!block_reuse_built()) GTEST_SKIP() << "held blocks are compiled out under AddressSanitizer";
    (void)::mallopt(M_MMAP_THRESHOLD, static_cast<int>(kHeldMinBytes));  // as configure_runtime sets it
    enable_block_reuse(true);
    release_held_blocks();
  }
  void TearDown() override { enable_block_reuse(false); }
};

TEST_F(HeldBlocksTest, AFreedLargeBlockServesTheNextAllocationOfItsSize) {
  ASSERT_TRUE(block_reuse_enabled());
  void* a = touched(3 * kMiB);
  ::operator delete(a);
  EXPECT_EQ(held_blocks().blocks, 1u);
  EXPECT_GE(held_blocks().bytes, 3 * kMiB);
  void* b = touched(3 * kMiB);
  EXPECT_EQ(b, a);
  EXPECT_EQ(held_blocks().blocks, 0u);
  ::operator delete(b);
}

TEST_F(HeldBlocksTest, AStdVectorOfTheSameSizeGetsTheSameMemory) {
  // std::vector frees with the sized delete.
  const double* first = nullptr;
  {
    std::vector<double> v(400000, 1.0);
    first = v.data();
  }
  EXPECT_EQ(held_blocks().blocks, 1u);
  std::vector<double> w(400000, 2.0);
  EXPECT_EQ(w.data(), first);
  EXPECT_EQ(w[399999], 2.0);
}

TEST_F(HeldBlocksTest, ASizeWithinTheSlackReusesAndOneBeyondItDoesNot) {
  void* a = touched(3 * kMiB);
  ::operator delete(a);
  void* b = touched(3 * kMiB - kHeldSlack / 2);
  EXPECT_EQ(b, a);
  ::operator delete(b);
  void* c = touched(3 * kMiB + 2 * kHeldSlack);
  EXPECT_EQ(held_blocks().blocks, 0u) << "a miss frees what is held";
  ::operator delete(c);
}

TEST_F(HeldBlocksTest, AMissFreesEveryHeldBlockBeforeTheNewOneSoThePeakDoesNotRise) {
  void* a = touched(8 * kMiB);
  void* b = touched(8 * kMiB);
  ::operator delete(a);
  ::operator delete(b);
  ASSERT_EQ(held_blocks().blocks, 2u);
  const std::size_t before = resident_bytes();  // the two held blocks are resident
  void* c = touched(12 * kMiB);
  EXPECT_EQ(held_blocks().blocks, 0u);
  const std::size_t after = resident_bytes();
  // Freed first: 16 MiB go, 12 come. Held on, it would be 12 MiB more.
  EXPECT_LT(static_cast<double>(after), static_cast<double>(before) + 2.0 * kMiB)
      << "before " << before << " after " << after;
  ::operator delete(c);
}

TEST_F(HeldBlocksTest, SmallBlocksAndBlocksFreedWithReuseOffAreNeverHeld) {
  void* small = touched(kHeldMinBytes / 2);
  ::operator delete(small);
  std::vector<char> smaller(1000);
  smaller.clear();
  smaller.shrink_to_fit();
  EXPECT_EQ(held_blocks().blocks, 0u);
  enable_block_reuse(false);
  void* large = touched(3 * kMiB);
  ::operator delete(large);
  EXPECT_EQ(held_blocks().blocks, 0u);
}

// A limit set on a running process (as prlimit does from outside): the
// next large allocation frees what is held, and nothing is held while it
// stands; lifted, blocks are held again.
TEST_F(HeldBlocksTest, AnAddressSpaceLimitFreesTheHeldBlocksAndHoldsNone) {
  rlimit old{};
  ASSERT_EQ(::getrlimit(RLIMIT_AS, &old), 0);
  ASSERT_EQ(old.rlim_cur, RLIM_INFINITY) << "the test needs an unlimited address space to start from";
  void* three = touched(3 * kMiB);
  void* five = touched(5 * kMiB);
  ::operator delete(three);
  ::operator delete(five);
  ASSERT_EQ(held_blocks().blocks, 2u);
  rlimit finite = old;
  finite.rlim_cur = rlim_t{1} << 45;  // 32 TiB: finite, and far above this process
  ASSERT_EQ(::setrlimit(RLIMIT_AS, &finite), 0);
  void* b = touched(3 * kMiB);
  EXPECT_EQ(held_blocks().blocks, 0u) << "the allocation under the limit freed the held blocks (without it: took one of them)";
  ::operator delete(b);
  EXPECT_EQ(held_blocks().blocks, 0u) << "a block freed under the limit is not held";
  ASSERT_EQ(::setrlimit(RLIMIT_AS, &old), 0);
  ::operator delete(touched(3 * kMiB));
  EXPECT_EQ(held_blocks().blocks, 1u) << "with the limit lifted blocks are held again";
}

// The environment decides when it is set; PMD_BLOCK_REUSE=0 frees what is
// held.
TEST_F(HeldBlocksTest, PmdBlockReuseTurnsItOnOrOff) {
  ::operator delete(touched(3 * kMiB));
  ASSERT_EQ(held_blocks().blocks, 1u);
  ASSERT_EQ(::setenv("PMD_BLOCK_REUSE", "0", 1), 0);
  configure_runtime(nullptr);
  EXPECT_FALSE(block_reuse_enabled());
  EXPECT_EQ(held_blocks().blocks, 0u);
  ASSERT_EQ(::setenv("PMD_BLOCK_REUSE", "1", 1), 0);
  configure_runtime(nullptr);
  EXPECT_TRUE(block_reuse_enabled());
  ASSERT_EQ(::unsetenv("PMD_BLOCK_REUSE"), 0);
}

TEST_F(HeldBlocksTest, NoMoreThanTheLimitsAreHeld) {
  std::vector<void*> blocks;
  for (std::size_t k = 0; k < kMaxHeldBlocks + 6; ++k) blocks.push_back(touched(kHeldMinBytes + k * 2 * kHeldSlack));
  for (void* p : blocks) ::operator delete(p);
  EXPECT_EQ(held_blocks().blocks, kMaxHeldBlocks);
  EXPECT_LE(held_blocks().bytes, kMaxHeldBytes);
  release_held_blocks();
  EXPECT_EQ(held_blocks().blocks, 0u);
  EXPECT_EQ(held_blocks().bytes, 0u);
}

TEST_F(HeldBlocksTest, ThreadsThatAllocateAndFreeLargeBlocksTogetherEachSeeTheirOwnData) {
  auto work = [](std::uint32_t id, bool* ok) {
    for (int round = 0; round < 300; ++round) {
      const std::size_t n = (1 + static_cast<std::size_t>(round % 3)) * 300000;  // three sizes, 2.4 .. 7.2 MB
      std::vector<std::uint32_t> v(n / sizeof(std::uint32_t) * 8, id);
      v[v.size() / 2] = id + static_cast<std::uint32_t>(round);
      std::this_thread::yield();
      if (v.front() != id || v.back() != id || v[v.size() / 2] != id + static_cast<std::uint32_t>(round)) *ok = false;
    }
  };
  bool ok1 = true, ok2 = true;
  std::thread t1(work, 1u, &ok1), t2(work, 1000u, &ok2);
  t1.join();
  t2.join();
  EXPECT_TRUE(ok1);
  EXPECT_TRUE(ok2);
  EXPECT_LE(held_blocks().blocks, kMaxHeldBlocks);
}

}  // namespace
