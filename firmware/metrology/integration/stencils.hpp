// Height differences along one grid line (the right-hand side g of the
// zonal system D z = g). A line is one row (x slopes) or one column (y
// slopes) with a validity flag per sample; a run is a maximal stretch of
// consecutive valid samples. Every valid neighbour pair (k, k+1) gets
// g[k] = z[k+1] - z[k]; other entries are NaN. Rules per method
// (docs/integration.md, "Stencils and fall-backs"):
//
//   TFLI  g_k = h (s_k + s_{k+1}) / 2                         (Southwell 1980)
//   HFLI  g_k = h (-s_{k-1} + 13 s_k + 13 s_{k+1} - s_{k+2}) / 24 when all four
//         samples are in the run, else the TFLI equation (Li et al. 2013;
//         boundary rule of Huang's reference code)
//   SLI   runs of >= 4 samples: exact integral of the not-a-knot cubic spline
//         through the run's slopes; runs of 2 or 3: TFLI (Huang et al. 2017)
//   SLIH  exact integral of the cubic Hermite interpolant matching slope and
//         slope derivative at both ends (paper eqs. 11-12):
//         g_k = h (s_k + s_{k+1}) / 2 + h^2 (s'_k - s'_{k+1}) / 12.
//         s'_k is the derivative of the polynomial interpolating the valid
//         samples of the line nearest k (at most kSlihMaxPoints, none farther
//         than kSlihReach, so a short gap is bridged), after dropping the
//         farthest samples until the derivative's noise gain sqrt(sum w^2)
//         is at most kSlihMaxGain (this limits one-sided stencils at edges).
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <unordered_map>
#include <vector>

#include "metrology/integration/integrate.hpp"

namespace pmd::integration_detail {

inline constexpr int kSlihMaxPoints = 9;   // degree <= 8
inline constexpr int kSlihReach = 8;       // samples, either side
inline constexpr double kSlihMaxGain = 3;  // per unit slope noise, in 1/h

// Derivative stencil at a node: s'_k h = sum w[q] s[k + offset[q]].
struct DerivativeStencil {
  int n = 0;
  std::array<int, kSlihMaxPoints> offset{};
  std::array<double, kSlihMaxPoints> w{};
};

// The SLIH stencil for the validity pattern around a node: bit r + kSlihReach
// is set when the sample at offset r in [-kSlihReach, kSlihReach] is valid
// (bit kSlihReach, the node itself, must be set).
DerivativeStencil slih_stencil(std::uint32_t pattern);

inline constexpr std::uint32_t kSlihFullPattern = (1u << (2 * kSlihReach + 1)) - 1;

// Scratch space and memoised stencils, reused across lines and solves.
struct LineWorkspace {
  std::vector<double> a, b, d, line, out;
  std::vector<std::uint8_t> valid;
  std::vector<std::uint32_t> patterns;
  DerivativeStencil centred = slih_stencil(kSlihFullPattern);
  std::unordered_map<std::uint32_t, DerivativeStencil> stencils;
};

// SLIH slope derivatives times the spacing (s'_k h) at every valid node of
// a row-major nx x ny map, along x (rows) or along y (columns); 0 elsewhere.
void slih_derivatives(std::span<const double> s, std::span<const std::uint8_t> valid, int nx, int ny, bool along_y,
                      std::span<double> d, LineWorkspace& ws);

// s, valid: the n samples of one line at spacing h (mm); g: n - 1 outputs.
void line_differences(Integrator method, std::span<const double> s, std::span<const std::uint8_t> valid, double h,
                      std::span<double> g, LineWorkspace& ws);

}  // namespace pmd::integration_detail
