// Keeps pmdd's idle-class bulk threads from starving. A SCHED_IDLE thread
// gives its core to any normal thread at once, which is what keeps the
// API's answers within milliseconds during a measurement; but it also gets
// nothing at all while other normal-priority work keeps the cores busy (a
// compile, a vendor's GUI), and a measurement that should take 4 s took
// 153 s. The guard watches the process's idle-class threads and moves one
// that is runnable but not running back into the normal class at its nice
// value: the work then takes longer in proportion to the load and never
// stalls (docs/decisions.md "Thread priorities").
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <thread>

namespace pmd::hal {

struct StarvationGuardOptions {
  std::chrono::milliseconds period{100};  // how often the threads are looked at
  int patience = 3;                       // starved periods in a row before a thread is moved
  double starved_below = 0.10;            // a period's CPU share below which a runnable thread is starved
};

class StarvationGuard {
 public:
  explicit StarvationGuard(StarvationGuardOptions options = {});
  ~StarvationGuard();
  StarvationGuard(const StarvationGuard&) = delete;
  StarvationGuard& operator=(const StarvationGuard&) = delete;

  // Threads moved into the normal class since the guard started.
  std::uint64_t promotions() const { return promotions_.load(); }

 private:
  struct Seen {
    std::int64_t cpu_ns = 0;
    int starved = 0;
  };
  void run();
  // One look at the threads, `since_last` after the one before.
  void look_once(std::chrono::steady_clock::duration since_last);

  StarvationGuardOptions options_;
  std::map<pid_t, Seen> seen_;  // idle-class threads by thread id, touched only by look_once
  std::atomic<std::uint64_t> promotions_{0};
  std::mutex mu_;
  std::condition_variable cv_;
  bool stopping_ = false;
  std::thread thread_;
};

// Whether a thread of this process that is in the idle class at `nice` may
// return to the normal class: with CAP_SYS_NICE, or an RLIMIT_NICE of at
// least 20 - nice (a unit's LimitNICE=; the soft limit is raised to the
// hard one first). Asked of the kernel, on a thread of its own.
bool can_leave_idle_class(int nice);

// The process's guard, started on first use and kept until exit: the
// scheduler's classes are the process's concern, not one object's, and
// make_bulk_thread puts a thread in the idle class only under it.
StarvationGuard& process_starvation_guard();

}  // namespace pmd::hal
