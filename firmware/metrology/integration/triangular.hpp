// Triangular solves with a supernodal Cholesky factor, in our own code
// instead of the BLAS's.
//
// CHOLMOD's supernodal solve calls the BLAS (dtrsv, dgemv) once per
// supernode, and which BLAS that is depends on the machine: Debian's ATLAS
// runs its reference dtrsv (half an RC round's time), OpenBLAS picks its
// kernels by the CPU's name and can pick one the CPU cannot run
// (docs/decisions.md "Our own triangular solves"). The solves are two
// passes over the factor, one multiply-add per value read; they need
// nothing a library tunes. Here each supernode's dense block is walked
// column by column in an order fixed by the code alone, so a solve gives
// the same bits on every x86-64, whichever BLAS is installed.
#pragma once

#include <cstddef>

#include "metrology/core/isa.hpp"

struct cholmod_factor_struct;  // cholmod.h's cholmod_factor

namespace pmd::integration_detail {

// A supernodal L L' factor as CHOLMOD lays it out (cholmod_factor with
// is_super and is_ll set, integer indices): supernode s holds the columns
// super[s] .. super[s+1]-1, its row indices s_rows[pi[s] .. pi[s+1]) (the
// first of them those columns themselves), and its values at x + px[s], a
// column-major block of (pi[s+1] - pi[s]) rows. L L' = P A P', with
// perm[k] the row of A that is row k of P A P'.
struct SupernodalFactor {
  int n = 0;
  int nsuper = 0;
  const int* perm = nullptr;
  const int* super = nullptr;
  const int* pi = nullptr;
  const int* px = nullptr;
  const int* s_rows = nullptr;
  const double* x = nullptr;
};

// The view of a CHOLMOD factor; valid while it lives and is not changed.
// Only for a supernodal L L' factor with integer indices.
SupernodalFactor supernodal_view(const cholmod_factor_struct& L);

// The most rows of any supernode: the scratch solve_supernodal needs.
std::size_t max_supernode_rows(const SupernodalFactor& L);

// Solves A x = b. y holds n values, w max_supernode_rows(L); b and x may be
// the same array. Built for each instruction set (metrology/core/isa.hpp),
// every one giving the same bits; the first form runs the widest this CPU
// has, the second the one named (which the CPU must have).
void solve_supernodal(const SupernodalFactor& L, const double* b, double* x, double* y, double* w);
void solve_supernodal(const SupernodalFactor& L, const double* b, double* x, double* y, double* w, cpu::Isa isa);

}  // namespace pmd::integration_detail
