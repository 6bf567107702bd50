// must(): the value of an Expected, or the end of the test. For helpers that
// return a value, where ASSERT_* cannot stop the test: a failed step throws,
// GoogleTest reports the test failed with the step and its error, and no
// later line dereferences an error.
#pragma once

#include <stdexcept>
#include <string>
#include <utility>

#include "base/status.hpp"

namespace pmd::test {

template <class T>
T must(Expected<T> e, const std::string& step) {
  if (!e.ok()) throw std::runtime_error(step + " failed: " + e.error().message());
  return std::move(e).value();
}

inline void must(const Status& s, const std::string& step) {
  if (!s.ok()) throw std::runtime_error(step + " failed: " + s.error().message());
}

}  // namespace pmd::test
