// The x86-64 instruction sets the hot loops are built for (the decode's
// kernels, the triangular solves), narrowest first, and which of them this
// CPU runs. Each loop is built once per set from one source, without
// floating-point contraction and with its order of operations fixed in
// the code, so that every set gives the same bits; a test compares them.
// On other architectures only the baseline exists.
#pragma once

#include <string_view>
#include <vector>

namespace pmd::cpu {

enum class Isa { kBaseline, kSse42, kAvx2, kAvx512 };
std::string_view name(Isa isa);
std::vector<Isa> supported();  // by this CPU, narrowest first
bool is_supported(Isa isa);
Isa widest();                  // supported().back(), found once

}  // namespace pmd::cpu

// A loop's body, inlined into each set's build of it: a function built
// for a set inlines only what it is given this way, at that set's width.
#define PMD_INLINE inline __attribute__((always_inline))

// Function attributes for a set's build of a loop (x86-64 only).
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define PMD_ISA_X86 1
#define PMD_TARGET_SSE42 __attribute__((target("sse4.2")))
#define PMD_TARGET_AVX2 __attribute__((target("avx2")))
#define PMD_TARGET_AVX512 __attribute__((target("avx512f,avx512bw,avx512dq,avx512vl")))
#else
#define PMD_ISA_X86 0
#endif

// The body of a loop's dispatcher: returns name_avx512(...), name_avx2(...)
// or, for the sets without a build of their own, name_baseline(...) (the
// loops that have an SSE4.2 build, the decode's, keep a table of their
// own).
#if PMD_ISA_X86
#define PMD_DISPATCH(isa, name, ...)           \
  do {                                         \
    switch (isa) {                             \
      case ::pmd::cpu::Isa::kAvx512:           \
        return name##_avx512(__VA_ARGS__);     \
      case ::pmd::cpu::Isa::kAvx2:             \
        return name##_avx2(__VA_ARGS__);       \
      default:                                 \
        return name##_baseline(__VA_ARGS__);   \
    }                                          \
  } while (0)
#else
#define PMD_DISPATCH(isa, name, ...) \
  do {                               \
    (void)(isa);                     \
    return name##_baseline(__VA_ARGS__); \
  } while (0)
#endif
