#include "metrology/integration/triangular.hpp"

#include <cholmod.h>

#include "metrology/core/isa.hpp"

#include <algorithm>

namespace pmd::integration_detail {

namespace {

// sum a[i] b[i] in eight fixed partial sums, so that the compiler may keep
// them in vector registers of any width (the additions' latency, not the
// memory, would bound one running sum) and the order of the additions is
// the code's, not the instruction set's.
PMD_INLINE double dot(const double* a, const double* b, int n) {
  double s[8] = {};
  int i = 0;
  for (; i + 8 <= n; i += 8)
    for (int l = 0; l < 8; ++l) s[l] += a[i + l] * b[i + l];
  double t = ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]));
  for (; i < n; ++i) t += a[i] * b[i];
  return t;
}

// w[i] -= a[i] v for i < n.
PMD_INLINE void axpy(const double* a, double v, double* w, int n) {
  for (int i = 0; i < n; ++i) w[i] -= a[i] * v;
}

// The factor's values stream through the solve once per pass, forward in
// the first, backward in the second, a column at a time; most columns are
// a few cache lines, too short for the hardware's prefetcher to run ahead
// of the loads. Asks for the lines kPrefetchAhead values further along
// the stream (before `at` in the backward pass).
constexpr std::ptrdiff_t kPrefetchAhead = 2048;  // 16 KiB: 2048 against 512, 8192 and 32768 in bench_integration
PMD_INLINE void prefetch_ahead(const double* at, int n, bool backward) {
  const double* p = backward ? at - kPrefetchAhead - n : at + kPrefetchAhead;
  for (int i = 0; i < n; i += 8) __builtin_prefetch(p + i);
}

// The solve, built below once per instruction set (metrology/core/isa.hpp)
// with dot and axpy inlined at its vector width: the same operations in
// the same order in each (eight fixed partial sums, no contraction), so
// the same bits.
PMD_INLINE void solve_impl(const SupernodalFactor& L, const double* b, double* x, double* y, double* w) {
  for (int k = 0; k < L.n; ++k) y[k] = b[L.perm[k]];

  // L y = P b, supernode by supernode: the diagonal block's columns solved
  // in w, which also gathers their updates of the rows below; those are
  // then added to y once per supernode.
  for (int s = 0; s < L.nsuper; ++s) {
    const int k1 = L.super[s], ncol = L.super[s + 1] - k1;
    const int* rows = L.s_rows + L.pi[s];
    const int nrow = L.pi[s + 1] - L.pi[s];
    const double* block = L.x + L.px[s];
    std::copy(y + k1, y + k1 + ncol, w);
    std::fill(w + ncol, w + nrow, 0.0);
    for (int j = 0; j < ncol; ++j) {
      const double* col = block + static_cast<std::ptrdiff_t>(j) * nrow;
      prefetch_ahead(col + j, nrow - j, false);
      w[j] /= col[j];
      axpy(col + j + 1, w[j], w + j + 1, nrow - j - 1);
    }
    std::copy(w, w + ncol, y + k1);
    for (int i = ncol; i < nrow; ++i) y[rows[i]] += w[i];
  }

  // L' y = y, in reverse: each column's unknown from the rows below it,
  // gathered into w beside the supernode's own.
  for (int s = L.nsuper - 1; s >= 0; --s) {
    const int k1 = L.super[s], ncol = L.super[s + 1] - k1;
    const int* rows = L.s_rows + L.pi[s];
    const int nrow = L.pi[s + 1] - L.pi[s];
    const double* block = L.x + L.px[s];
    std::copy(y + k1, y + k1 + ncol, w);
    for (int i = ncol; i < nrow; ++i) w[i] = y[rows[i]];
    for (int j = ncol - 1; j >= 0; --j) {
      const double* col = block + static_cast<std::ptrdiff_t>(j) * nrow;
      prefetch_ahead(col + j, nrow - j, true);
      w[j] = (w[j] - dot(col + j + 1, w + j + 1, nrow - j - 1)) / col[j];
    }
    std::copy(w, w + ncol, y + k1);
  }

  for (int k = 0; k < L.n; ++k) x[L.perm[k]] = y[k];
}

void solve_baseline(const SupernodalFactor& L, const double* b, double* x, double* y, double* w) { solve_impl(L, b, x, y, w); }
#if PMD_ISA_X86
PMD_TARGET_AVX2 void solve_avx2(const SupernodalFactor& L, const double* b, double* x, double* y, double* w) {
  solve_impl(L, b, x, y, w);
}
PMD_TARGET_AVX512 void solve_avx512(const SupernodalFactor& L, const double* b, double* x, double* y, double* w) {
  solve_impl(L, b, x, y, w);
}
#endif

}  // namespace

SupernodalFactor supernodal_view(const cholmod_factor& L) {
  SupernodalFactor f;
  f.n = static_cast<int>(L.n);
  f.nsuper = static_cast<int>(L.nsuper);
  f.perm = static_cast<const int*>(L.Perm);
  f.super = static_cast<const int*>(L.super);
  f.pi = static_cast<const int*>(L.pi);
  f.px = static_cast<const int*>(L.px);
  f.s_rows = static_cast<const int*>(L.s);
  f.x = static_cast<const double*>(L.x);
  return f;
}

std::size_t max_supernode_rows(const SupernodalFactor& L) {
  int most = 0;
  for (int s = 0; s < L.nsuper; ++s) most = std::max(most, L.pi[s + 1] - L.pi[s]);
  return static_cast<std::size_t>(most);
}

void solve_supernodal(const SupernodalFactor& L, const double* b, double* x, double* y, double* w, cpu::Isa isa) {
  PMD_DISPATCH(isa, solve, L, b, x, y, w);  // SSE4.2 adds nothing to these loops
}

void solve_supernodal(const SupernodalFactor& L, const double* b, double* x, double* y, double* w) {
  solve_supernodal(L, b, x, y, w, cpu::widest());
}

}  // namespace pmd::integration_detail
