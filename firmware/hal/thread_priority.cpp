#include "hal/thread_priority.hpp"

#include "hal/starvation_guard.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <unistd.h>

#include <exception>

namespace pmd::hal {

void make_bulk_thread(BulkPriority priority) {
  (void)::setpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()), priority.nice);
  sched_param none{};
  none.sched_priority = 0;
  // The idle class only where the starvation guard can take a thread out
  // of it again; otherwise the normal class at the nice value, as "nice".
  // Both start a thread, which can fail when memory runs out: then the
  // normal class too, never an exception from here.
  bool guarded = false;
  if (priority.scheduling == BulkScheduling::kIdle) {
    try {
      guarded = can_leave_idle_class(priority.nice);
      if (guarded) (void)process_starvation_guard();
    } catch (const std::exception&) {
      guarded = false;
    }
  }
  if (!guarded) {
    (void)::pthread_setschedparam(::pthread_self(), SCHED_OTHER, &none);
    return;
  }
  // The fair scheduler preempts a SCHED_IDLE thread as soon as a normal
  // one wakes on its core. A nice value only shrinks a thread's share: a
  // status call's thread that wakes behind one at nice 5 or 19 can wait
  // out that thread's slice, up to a scheduler tick (4 ms at HZ=250),
  // which is what the API's p99 showed (docs/performance.md "API").
  (void)::pthread_setschedparam(::pthread_self(), SCHED_IDLE, &none);
}

const char* to_string(BulkScheduling scheduling) { return scheduling == BulkScheduling::kIdle ? "idle" : "nice"; }

std::optional<BulkScheduling> parse_bulk_scheduling(const std::string& text) {
  if (text == "idle") return BulkScheduling::kIdle;
  if (text == "nice") return BulkScheduling::kNice;
  return std::nullopt;
}

}  // namespace pmd::hal
