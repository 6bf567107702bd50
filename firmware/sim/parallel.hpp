// A tiny fork-join helper for the simulator (not for metrology, which owns
// no threads). Splits [0, n) into `threads` contiguous chunks, runs
// f(begin, end, chunk) on each, joins, and rethrows the first exception.
#pragma once

#include <algorithm>
#include <exception>
#include <system_error>
#include <thread>
#include <vector>

namespace pmd::sim::detail {

template <class F>
void parallel_chunks(int n, int threads, F&& f) {
  threads = std::clamp(threads, 1, std::max(n, 1));
  if (threads == 1) {
    f(0, n, 0);
    return;
  }
  std::vector<std::exception_ptr> errors(static_cast<std::size_t>(threads));
  auto chunk = [&](int k) {
    const int begin = static_cast<int>(static_cast<long long>(n) * k / threads);
    const int end = static_cast<int>(static_cast<long long>(n) * (k + 1) / threads);
    try {
      f(begin, end, k);
    } catch (...) {
      errors[static_cast<std::size_t>(k)] = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(threads));
  int started = 0;
  // A thread that cannot start (EAGAIN: no address space left for its
  // stack) leaves its chunk, and those after it, to this thread: slower,
  // never an exception that would leave the started threads joinable
  // (std::terminate, pmdd gone) and their captures destroyed under them.
  for (; started < threads; ++started) {
    try {
      pool.emplace_back(chunk, started);
    } catch (const std::system_error&) {
      break;
    }
  }
  for (int k = started; k < threads; ++k) chunk(k);
  for (auto& t : pool) t.join();
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
}

}  // namespace pmd::sim::detail
