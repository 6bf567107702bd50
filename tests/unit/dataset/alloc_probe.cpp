#include "alloc_probe.hpp"

#include <cstdlib>
#include <new>

namespace {

// One probe at a time, on the test's thread; plain globals suffice (the
// code under test allocates on that thread only).
bool g_active = false;
std::size_t g_largest = 0, g_requests = 0;
std::optional<std::size_t> g_fail_at;
bool g_failed = false;

void* allocate(std::size_t n) {
  if (g_active) {
    if (g_fail_at && g_requests == *g_fail_at) {
      ++g_requests;
      g_failed = true;
      throw std::bad_alloc();
    }
    ++g_requests;
    if (n > g_largest) g_largest = n;
  }
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}

}  // namespace

void* operator new(std::size_t n) { return allocate(n); }
void* operator new[](std::size_t n) { return allocate(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace pmd::test {

AllocProbe::AllocProbe(std::optional<std::size_t> fail_at) {
  g_largest = g_requests = 0;
  g_fail_at = fail_at;
  g_failed = false;
  g_active = true;
}
AllocProbe::~AllocProbe() { g_active = false; }
std::size_t AllocProbe::largest() const { return g_largest; }
std::size_t AllocProbe::requests() const { return g_requests; }
bool AllocProbe::failed() const { return g_failed; }

}  // namespace pmd::test
