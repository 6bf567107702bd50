#include "hal/starvation_guard.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <system_error>

namespace pmd::hal {
namespace {

// The CPU clock of another thread of this process, as glibc's
// pthread_getcpuclockid builds it from a thread id (the guard knows the
// threads by id, from /proc, not by pthread_t): the id in the upper bits,
// "per thread" and "scheduler time" in the lower three.
std::int64_t thread_cpu_ns(pid_t tid) {
  const clockid_t clock = static_cast<clockid_t>((~static_cast<unsigned>(tid)) << 3U) | 4 | 2;
  timespec t{};
  if (::clock_gettime(clock, &t) != 0) return -1;
  return static_cast<std::int64_t>(t.tv_sec) * 1'000'000'000 + t.tv_nsec;
}

// The one-letter state of /proc/self/task/<tid>/stat ('R' runnable or
// running), after the command name, which may itself hold ") ".
char thread_state(pid_t tid) {
  std::ifstream in("/proc/self/task/" + std::to_string(tid) + "/stat");
  std::string line;
  if (!std::getline(in, line)) return '?';
  const auto close = line.rfind(')');
  if (close == std::string::npos || close + 2 >= line.size()) return '?';
  return line[close + 2];
}

}  // namespace

StarvationGuard::StarvationGuard(StarvationGuardOptions options) : options_(options) {
  thread_ = std::thread([this] { run(); });
}

StarvationGuard::~StarvationGuard() {
  {
    std::lock_guard lock(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void StarvationGuard::run() {
  auto last = std::chrono::steady_clock::now();
  std::unique_lock lock(mu_);
  while (!cv_.wait_for(lock, options_.period, [&] { return stopping_; })) {
    const auto now = std::chrono::steady_clock::now();
    lock.unlock();
    look_once(now - last);
    lock.lock();
    last = now;
  }
}

void StarvationGuard::look_once(std::chrono::steady_clock::duration since_last) {
  const double window_ns = static_cast<double>(std::chrono::duration_cast<std::chrono::nanoseconds>(since_last).count());
  std::set<pid_t> alive;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator("/proc/self/task", ec)) {
    const pid_t tid = static_cast<pid_t>(std::stol(entry.path().filename().string()));
    if (::sched_getscheduler(tid) != SCHED_IDLE) continue;
    const std::int64_t cpu = thread_cpu_ns(tid);
    if (cpu < 0) continue;  // it ended between the listing and now
    alive.insert(tid);
    auto [it, fresh] = seen_.try_emplace(tid, Seen{cpu, 0});
    if (fresh) continue;
    const double share = window_ns > 0 ? static_cast<double>(cpu - it->second.cpu_ns) / window_ns : 1.0;
    it->second.cpu_ns = cpu;
    const bool starved = share < options_.starved_below && thread_state(tid) == 'R';
    it->second.starved = starved ? it->second.starved + 1 : 0;
    if (it->second.starved < options_.patience) continue;
    // Its nice value stays what make_bulk_thread gave it: the normal class
    // at that value is the share the "nice" scheduling would have given.
    sched_param none{};
    // A refusal (the right lost since make_bulk_thread asked) is tried
    // again after as many starved looks.
    if (::sched_setscheduler(tid, SCHED_OTHER, &none) == 0) {
      ++promotions_;
      alive.erase(tid);
    } else {
      it->second.starved = 0;
    }
  }
  std::erase_if(seen_, [&](const auto& kv) { return !alive.count(kv.first); });
}

bool can_leave_idle_class(int nice) {
  rlimit limit{};
  if (::getrlimit(RLIMIT_NICE, &limit) == 0 && limit.rlim_cur < limit.rlim_max) {
    limit.rlim_cur = limit.rlim_max;
    (void)::setrlimit(RLIMIT_NICE, &limit);
  }
  // The kernel's answer, not a reading of capabilities and limits: a
  // thread of its own goes into the idle class at `nice` and tries to
  // come back (a thread start, about 50 us, once per bulk job).
  bool can = false;
  std::thread([&] {
    (void)::setpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()), nice);
    sched_param none{};
    if (::pthread_setschedparam(::pthread_self(), SCHED_IDLE, &none) != 0) return;
    can = ::pthread_setschedparam(::pthread_self(), SCHED_OTHER, &none) == 0;
  }).join();
  return can;
}

StarvationGuard& process_starvation_guard() {
  static StarvationGuard guard;
  return guard;
}

}  // namespace pmd::hal
