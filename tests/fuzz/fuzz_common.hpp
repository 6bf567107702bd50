// Shared by the libFuzzer targets: the input as text or bytes, and an
// optional report of why an input was refused (PMD_FUZZ_VERBOSE=1), used to
// check that the seed corpora are accepted.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <span>
#include <string_view>

#include "base/status.hpp"

namespace pmd::fuzz {

inline std::string_view as_text(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

inline std::span<const unsigned char> as_bytes(const std::uint8_t* data, std::size_t size) { return {data, size}; }

inline void report(const Error& e) {
  static const bool verbose = std::getenv("PMD_FUZZ_VERBOSE") != nullptr;
  if (verbose) std::fprintf(stderr, "refused: %s\n", e.message().c_str());
}

template <class T>
void report(const Expected<T>& r) {
  if (!r.ok()) report(r.error());
  else if (std::getenv("PMD_FUZZ_VERBOSE")) std::fprintf(stderr, "accepted\n");
}

// What was accepted and written back must read back: otherwise our own
// writer produces files our reader refuses. Says why, then crashes so
// that libFuzzer keeps the input.
template <class T>
void must_read_back(const Expected<T>& back) {
  if (back.ok()) return;
  std::fprintf(stderr, "accepted input does not read back after writing: %s\n", back.error().message().c_str());
  __builtin_trap();
}

}  // namespace pmd::fuzz
