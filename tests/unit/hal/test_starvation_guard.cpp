// The starvation guard (hal/starvation_guard.hpp): an idle-class thread
// that other work keeps from running is moved to the normal class; one
// that waits is not; without the right to leave the idle class a bulk
// thread never enters it.
#include <gtest/gtest.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <vector>

#include "hal/starvation_guard.hpp"
#include "hal/thread_priority.hpp"

namespace pmd::hal {
namespace {

using namespace std::chrono_literals;

int policy_of(pid_t tid) { return ::sched_getscheduler(tid); }

// Normal-priority threads that keep every core busy until they are told
// to stop: more of them than cores, so none is left for an idle thread.
class Burners {
 public:
  Burners() {
    const unsigned n = std::max(1U, std::thread::hardware_concurrency()) + 1;
    for (unsigned k = 0; k < n; ++k)
      threads_.emplace_back([this] {
        volatile std::uint64_t x = 0;
        while (!stop_.load(std::memory_order_relaxed)) x = x + 1;
      });
  }
  ~Burners() {
    stop_ = true;
    for (auto& t : threads_) t.join();
  }

 private:
  std::atomic<bool> stop_{false};
  std::vector<std::thread> threads_;
};

TEST(StarvationGuard, AnIdleThreadThatOtherWorkStarvesIsMovedToTheNormalClassAtItsNice) {
  ASSERT_TRUE(can_leave_idle_class(5)) << "the test runs with CAP_SYS_NICE or RLIMIT_NICE >= 15";
  const std::uint64_t before = process_starvation_guard().promotions();
  std::atomic<pid_t> tid{0};
  std::atomic<bool> stop{false};
  std::atomic<std::uint64_t> spins{0};
  std::thread bulk([&] {
    make_bulk_thread(BulkPriority{BulkScheduling::kIdle, 5});
    tid = ::gettid();
    while (!stop.load(std::memory_order_relaxed)) spins.fetch_add(1, std::memory_order_relaxed);
  });
  while (tid.load() == 0) std::this_thread::sleep_for(1ms);
  EXPECT_EQ(policy_of(tid), SCHED_IDLE);
  const auto start = std::chrono::steady_clock::now();
  std::chrono::steady_clock::duration moved_after{};
  std::uint64_t spins_after = 0;
  {
    Burners burners;
    while (policy_of(tid) == SCHED_IDLE && std::chrono::steady_clock::now() - start < 10s) std::this_thread::sleep_for(10ms);
    moved_after = std::chrono::steady_clock::now() - start;
    // Moved, it runs beside the burners: at nice 5 against their 0 it
    // has about a third of one burner's share, far from nothing.
    const std::uint64_t at_move = spins.load();
    std::this_thread::sleep_for(500ms);
    spins_after = spins.load() - at_move;
  }
  EXPECT_EQ(policy_of(tid), SCHED_OTHER);
  EXPECT_EQ(::getpriority(PRIO_PROCESS, static_cast<id_t>(tid.load())), 5);
  EXPECT_LT(moved_after, 2s) << "three starved looks of 100 ms, and the load's own delay";
  EXPECT_GT(spins_after, 0U);
  EXPECT_GE(process_starvation_guard().promotions(), before + 1);
  ::testing::Test::RecordProperty("moved_after_ms", std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(moved_after).count()));
  stop = true;
  bulk.join();
}

TEST(StarvationGuard, AnIdleThreadThatWaitsIsLeftInTheIdleClass) {
  std::mutex mu;
  std::condition_variable cv;
  bool go = false;
  std::atomic<pid_t> tid{0};
  std::thread bulk([&] {
    make_bulk_thread(BulkPriority{BulkScheduling::kIdle, 5});
    tid = ::gettid();
    std::unique_lock lock(mu);
    cv.wait(lock, [&] { return go; });
  });
  while (tid.load() == 0) std::this_thread::sleep_for(1ms);
  {
    Burners burners;  // the cores are busy, but the thread does not want one
    std::this_thread::sleep_for(800ms);
  }
  EXPECT_EQ(policy_of(tid), SCHED_IDLE);
  {
    std::lock_guard lock(mu);
    go = true;
  }
  cv.notify_all();
  bulk.join();
}

TEST(StarvationGuard, AJobStartsInTheIdleClassAgain) {
  std::thread([] {
    make_bulk_thread(BulkPriority{BulkScheduling::kIdle, 5});
    sched_param none{};
    ASSERT_EQ(::sched_setscheduler(0, SCHED_OTHER, &none), 0);  // as the guard moves it
    make_bulk_thread(BulkPriority{BulkScheduling::kIdle, 5});
    EXPECT_EQ(policy_of(0), SCHED_IDLE);
  }).join();
}

// In a child that is not root, with RLIMIT_NICE at its default of 0 (a
// unit without LimitNICE=, a supervisor's child): no nice value may leave
// the idle class, so a bulk thread stays in the normal class at its nice.
// (A raised limit cannot be tried here: raising RLIMIT_NICE's hard limit
// needs CAP_SYS_RESOURCE, which this container does not give root.)
TEST(StarvationGuard, WithoutTheRightToLeaveTheIdleClassABulkThreadStaysNormal) {
  if (::geteuid() != 0) GTEST_SKIP() << "needs root, to drop to another user in a child";
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const rlimit none{0, 0};
    if (::setrlimit(RLIMIT_NICE, &none) != 0 || ::setresgid(65534, 65534, 65534) != 0 || ::setresuid(65534, 65534, 65534) != 0) ::_exit(10);
    if (can_leave_idle_class(5) || can_leave_idle_class(19)) ::_exit(11);
    int policy = -1, nice = -100;
    std::thread([&] {
      make_bulk_thread(BulkPriority{BulkScheduling::kIdle, 5});
      policy = ::sched_getscheduler(0);
      nice = ::getpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()));
    }).join();
    ::_exit(policy == SCHED_OTHER && nice == 5 ? 0 : 12);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "10 set-up, 11 allowed to leave the idle class, 12 not the normal class at nice 5";
}

}  // namespace
}  // namespace pmd::hal
