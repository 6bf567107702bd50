// Replaces the global operator new of the test binary (alloc_probe.cpp) to
// see what code under test allocates: the largest single request while a
// probe is alive, and optionally one failing allocation (std::bad_alloc at
// the n-th request) to check that no Expected API lets it escape.
// OpenCV allocates with its own allocator and is not seen.
#pragma once

#include <cstddef>
#include <optional>

namespace pmd::test {

class AllocProbe {
 public:
  // fail_at: the 0-based index of the request that throws, counted from
  // construction; empty: none fails.
  explicit AllocProbe(std::optional<std::size_t> fail_at = std::nullopt);
  ~AllocProbe();
  AllocProbe(const AllocProbe&) = delete;
  AllocProbe& operator=(const AllocProbe&) = delete;

  std::size_t largest() const;   // bytes of the largest request
  std::size_t requests() const;  // requests seen
  bool failed() const;           // the failing request was reached
};

}  // namespace pmd::test
