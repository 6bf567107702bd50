// Bulk threads: what the kernel says their class and nice value are, and
// that the threads they start inherit them (the simulated world's tracing
// starts its own).
#include <gtest/gtest.h>
#include <sched.h>
#include <sys/resource.h>
#include <unistd.h>

#include <stdexcept>
#include <thread>

#include "hal/thread_priority.hpp"

namespace pmd::hal {
namespace {

struct Seen {
  int policy = -1;
  int nice = -100;
};

Seen now() { return Seen{::sched_getscheduler(0), ::getpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()))}; }

TEST(BulkThread, IdleClassAtItsNiceValueAndInheritedByItsThreads) {
  Seen self, child;
  std::thread([&] {
    make_bulk_thread(BulkPriority{BulkScheduling::kIdle, 7});
    self = now();
    std::thread([&] { child = now(); }).join();
  }).join();
  EXPECT_EQ(self.policy, SCHED_IDLE);
  EXPECT_EQ(self.nice, 7);
  EXPECT_EQ(child.policy, SCHED_IDLE);
  EXPECT_EQ(child.nice, 7);
  // The calling thread is left as it was.
  EXPECT_EQ(now().policy, SCHED_OTHER);
}

TEST(BulkThread, NiceSchedulingStaysInTheNormalClass) {
  Seen self;
  std::thread([&] {
    make_bulk_thread(BulkPriority{BulkScheduling::kNice, 11});
    self = now();
  }).join();
  EXPECT_EQ(self.policy, SCHED_OTHER);
  EXPECT_EQ(self.nice, 11);
}

TEST(BulkThread, RunAsBulkReturnsItsValueAndRethrows) {
  const Seen seen = run_as_bulk(BulkPriority{}, [] { return now(); });
  EXPECT_EQ(seen.policy, SCHED_IDLE);
  EXPECT_EQ(seen.nice, 5);
  EXPECT_THROW(run_as_bulk(BulkPriority{}, []() -> int { throw std::runtime_error("traced nothing"); }), std::runtime_error);
  bool ran = false;
  run_as_bulk(BulkPriority{BulkScheduling::kNice, 3}, [&] { ran = now().nice == 3; });
  EXPECT_TRUE(ran);
}

TEST(BulkThread, SchedulingNamesAsTheConfigSpellsThem) {
  EXPECT_EQ(parse_bulk_scheduling("idle"), BulkScheduling::kIdle);
  EXPECT_EQ(parse_bulk_scheduling("nice"), BulkScheduling::kNice);
  EXPECT_EQ(parse_bulk_scheduling("realtime"), std::nullopt);
  EXPECT_EQ(parse_bulk_scheduling("Idle"), std::nullopt);
  EXPECT_STREQ(to_string(BulkScheduling::kIdle), "idle");
  EXPECT_STREQ(to_string(BulkScheduling::kNice), "nice");
}

}  // namespace
}  // namespace pmd::hal
