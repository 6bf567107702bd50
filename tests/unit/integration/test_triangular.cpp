// The supernodal triangular solves (metrology/integration/triangular.hpp)
// against CHOLMOD's own, on factors CHOLMOD made.
#include "metrology/integration/triangular.hpp"

#include <cholmod.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <random>
#include <vector>

namespace pmd::integration_detail {
namespace {

// A weighted 5-point Laplacian on an nx x ny grid with holes, plus a small
// diagonal so it is positive definite without pinning: the structure of the
// zonal normal matrix, with random weights so no symmetry hides an index
// mistake. Upper triangle, CSC.
cholmod_sparse* grid_matrix(int nx, int ny, unsigned seed, cholmod_common* c) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> weight(0.2, 2.0);
  std::bernoulli_distribution hole(0.05);
  std::vector<int> col(static_cast<std::size_t>(nx) * ny, -1);
  int n = 0;
  for (auto& k : col)
    if (!hole(rng)) k = n++;
  std::vector<std::vector<std::pair<int, double>>> upper(n);
  std::vector<double> diag(n, 1e-3);
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const int p = col[j * nx + i];
      if (p < 0) continue;
      for (int q : {i + 1 < nx ? col[j * nx + i + 1] : -1, j + 1 < ny ? col[(j + 1) * nx + i] : -1}) {
        if (q < 0) continue;
        const double w = weight(rng);
        diag[p] += w;
        diag[q] += w;
        upper[std::max(p, q)].push_back({std::min(p, q), -w});
      }
    }
  std::size_t nnz = n;
  for (const auto& u : upper) nnz += u.size();
  cholmod_sparse* A = cholmod_allocate_sparse(n, n, nnz, 1, 1, 1, CHOLMOD_REAL, c);
  auto* Ap = static_cast<int*>(A->p);
  auto* Ai = static_cast<int*>(A->i);
  auto* Ax = static_cast<double*>(A->x);
  int k = 0;
  for (int q = 0; q < n; ++q) {
    Ap[q] = k;
    std::sort(upper[q].begin(), upper[q].end());
    for (auto [r, v] : upper[q]) Ai[k] = r, Ax[k++] = v;
    Ai[k] = q, Ax[k++] = diag[q];
  }
  Ap[n] = k;
  return A;
}

struct Case {
  int nx, ny;
  int ordering;
};

// CHOLMOD's supernodal L L' factor of a grid_matrix, freed with it; L is
// null when the analysis or the factorization failed.
struct GridFactor {
  cholmod_common c;
  cholmod_sparse* A = nullptr;
  cholmod_factor* L = nullptr;
  GridFactor(const Case& cs, unsigned seed) {
    cholmod_start(&c);
    c.print = 0;
    c.supernodal = CHOLMOD_SUPERNODAL;
    c.nmethods = 1;
    c.method[0].ordering = cs.ordering;
    A = grid_matrix(cs.nx, cs.ny, seed, &c);
    L = cholmod_analyze(A, &c);
    if (L != nullptr && (!cholmod_factorize(A, L, &c) || c.status != CHOLMOD_OK)) cholmod_free_factor(&L, &c);
  }
  ~GridFactor() {
    if (L != nullptr) cholmod_free_factor(&L, &c);
    cholmod_free_sparse(&A, &c);
    cholmod_finish(&c);
  }
  GridFactor(const GridFactor&) = delete;
  GridFactor& operator=(const GridFactor&) = delete;
};

TEST(SupernodalSolve, AgreesWithCholmodsOwnOnGridMatrices) {
  for (const Case& cs : {Case{40, 30, CHOLMOD_AMD}, Case{97, 61, CHOLMOD_AMD}, Case{97, 61, CHOLMOD_NESDIS},
                         Case{3, 200, CHOLMOD_NATURAL}, Case{1, 50, CHOLMOD_AMD}}) {
    GridFactor g(cs, 7u + static_cast<unsigned>(cs.nx));
    cholmod_common& c = g.c;
    ASSERT_NE(g.L, nullptr);
    const cholmod_factor* L = g.L;
    ASSERT_TRUE(L->is_super && L->is_ll);
    const SupernodalFactor f = supernodal_view(*L);
    // Supernodes wider than a column and taller than their width, or the
    // test exercises only part of the loops.
    int widest = 0, most_below = 0;
    for (int s = 0; s < f.nsuper; ++s) {
      const int ncol = f.super[s + 1] - f.super[s];
      widest = std::max(widest, ncol);
      most_below = std::max(most_below, f.pi[s + 1] - f.pi[s] - ncol);
    }
    if (cs.nx >= 40) {  // the strips have narrow supernodes by nature
      EXPECT_GT(widest, 4) << cs.nx << "x" << cs.ny;
      EXPECT_GT(most_below, 4) << cs.nx << "x" << cs.ny;
    }

    const int n = f.n;
    cholmod_dense* B = cholmod_zeros(n, 1, CHOLMOD_REAL, &c);
    std::mt19937 rng(3);
    std::normal_distribution<double> normal;
    auto* b = static_cast<double*>(B->x);
    for (int k = 0; k < n; ++k) b[k] = normal(rng);
    cholmod_dense* X = cholmod_solve(CHOLMOD_A, g.L, B, &c);
    ASSERT_NE(X, nullptr);
    const auto* want = static_cast<const double*>(X->x);

    std::vector<double> x(n), y(n), w(max_supernode_rows(f));
    solve_supernodal(f, b, x.data(), y.data(), w.data());
    double scale = 0, worst = 0;
    for (int k = 0; k < n; ++k) {
      scale = std::max(scale, std::abs(want[k]));
      worst = std::max(worst, std::abs(x[k] - want[k]));
    }
    EXPECT_LE(worst, 1e-12 * scale) << cs.nx << "x" << cs.ny << " ordering " << cs.ordering;

    // In place (b and x the same array), as integrate() calls it.
    std::vector<double> inplace(b, b + n);
    solve_supernodal(f, inplace.data(), inplace.data(), y.data(), w.data());
    EXPECT_EQ(inplace, x);

    cholmod_free_dense(&X, &c);
    cholmod_free_dense(&B, &c);
  }
}

// Each instruction set's build of the solve (metrology/core/isa.hpp) gives
// the baseline's bits, on factors with wide and tall supernodes and on a
// strip of narrow ones. The CPU runs what it has: this machine type all
// three (AMD EPYC, AVX-512), the target rig's qemu64 the baseline only.
TEST(SupernodalSolve, EveryInstructionSetGivesTheSameBits) {
  const std::vector<cpu::Isa> isas = cpu::supported();
  std::printf("instruction sets:");
  for (cpu::Isa isa : isas) std::printf(" %s", std::string(cpu::name(isa)).c_str());
  std::printf("\n");
  for (const Case& cs : {Case{97, 61, CHOLMOD_AMD}, Case{120, 90, CHOLMOD_NESDIS}, Case{3, 200, CHOLMOD_NATURAL}}) {
    GridFactor g(cs, 11u + static_cast<unsigned>(cs.ny));
    ASSERT_NE(g.L, nullptr);
    const SupernodalFactor f = supernodal_view(*g.L);
    const int n = f.n;
    std::mt19937 rng(5);
    std::normal_distribution<double> normal;
    std::vector<double> b(n), y(n), w(max_supernode_rows(f));
    for (double& v : b) v = normal(rng);
    std::vector<double> base(n);
    solve_supernodal(f, b.data(), base.data(), y.data(), w.data(), cpu::Isa::kBaseline);
    for (cpu::Isa isa : isas) {
      std::vector<double> x(n);
      solve_supernodal(f, b.data(), x.data(), y.data(), w.data(), isa);
      EXPECT_EQ(std::memcmp(x.data(), base.data(), sizeof(double) * n), 0)
          << cpu::name(isa) << " on " << cs.nx << "x" << cs.ny;
    }
    std::vector<double> widest(n);
    solve_supernodal(f, b.data(), widest.data(), y.data(), w.data());
    EXPECT_EQ(std::memcmp(widest.data(), base.data(), sizeof(double) * n), 0) << "the default";
  }
}

}  // namespace
}  // namespace pmd::integration_detail
