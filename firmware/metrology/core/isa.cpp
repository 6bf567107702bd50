#include "metrology/core/isa.hpp"

namespace pmd::cpu {

std::string_view name(Isa isa) {
  switch (isa) {
    case Isa::kBaseline:
      return "baseline";
    case Isa::kSse42:
      return "sse4.2";
    case Isa::kAvx2:
      return "avx2";
    case Isa::kAvx512:
      return "avx512";
  }
  return "?";
}

bool is_supported(Isa isa) {
  switch (isa) {
    case Isa::kBaseline:
      return true;
#if PMD_ISA_X86
    case Isa::kSse42:
      return __builtin_cpu_supports("sse4.2");
    case Isa::kAvx2:
      return __builtin_cpu_supports("avx2");
    case Isa::kAvx512:
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
             __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl");
#endif
    default:
      return false;
  }
}

std::vector<Isa> supported() {
  std::vector<Isa> out;
  for (Isa isa : {Isa::kBaseline, Isa::kSse42, Isa::kAvx2, Isa::kAvx512})
    if (is_supported(isa)) out.push_back(isa);
  return out;
}

Isa widest() {
  static const Isa found = supported().back();
  return found;
}

}  // namespace pmd::cpu
