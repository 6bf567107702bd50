// How pmdd's bulk threads (processing, and the simulated hardware's
// rendering) yield the CPU to its control plane (the sequencer, the API's
// and the PLC's server threads): docs/decisions.md "Thread priorities".
#pragma once

#include <exception>
#include <optional>
#include <string>
#include <thread>
#include <type_traits>
#include <utility>

namespace pmd::hal {

enum class BulkScheduling {
  kIdle,  // SCHED_IDLE: a control-plane thread that wakes takes the CPU from it at once
  kNice,  // SCHED_OTHER at a raised nice value: a smaller share, but a woken thread may wait out its slice
};

struct BulkPriority {
  BulkScheduling scheduling = BulkScheduling::kIdle;
  int nice = 5;  // 0 .. 19; under kIdle it only orders bulk threads that leave the idle class
};

// Makes the calling thread a bulk one; threads it starts afterwards
// inherit that. Lowering one's own priority needs no privilege; a failure
// (a seccomp filter, say) leaves the thread as it was and is not an error.
void make_bulk_thread(BulkPriority priority);

// Runs f() on a new bulk thread and waits for it: bulk work that a
// control-plane thread asks for, such as the simulated world tracing a
// newly placed wafer. What f throws is rethrown here.
template <class F>
auto run_as_bulk(BulkPriority priority, F&& f) {
  using R = std::invoke_result_t<F&>;
  std::conditional_t<std::is_void_v<R>, bool, std::optional<R>> out{};
  std::exception_ptr error;
  std::thread([&] {
    make_bulk_thread(priority);
    try {
      if constexpr (std::is_void_v<R>)
        f();
      else
        out.emplace(f());
    } catch (...) {
      error = std::current_exception();
    }
  }).join();
  if (error) std::rethrow_exception(error);
  if constexpr (!std::is_void_v<R>) return std::move(*out);
}

// "idle" or "nice", as the config spells them; parse_bulk_scheduling is
// its inverse (nothing for any other text).
const char* to_string(BulkScheduling scheduling);
std::optional<BulkScheduling> parse_bulk_scheduling(const std::string& text);

}  // namespace pmd::hal
