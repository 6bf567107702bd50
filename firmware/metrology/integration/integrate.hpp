// Zonal integration of slope maps into a height map (paper section 5).
//
// Southwell configuration: heights and slopes live on the same grid nodes.
// Every pair of 4-neighbouring nodes where both slopes are finite gives one
// height-difference equation z_q - z_p = g_pq; the four methods differ only
// in how g is computed from the slopes along the row or column run through
// p and q (see stencils.hpp and docs/integration.md). The least-squares
// solution of D z = g (x equations weighted 1/dx^2, y equations 1/dy^2) is
// found by a sparse Cholesky factorization (CHOLMOD) of the normal matrix,
// which depends only on the valid-sample mask and the spacing, so it can be
// cached and reused by every later solve on the same mask, whatever the
// method.
//
// Integration constant: the caller names a seed point in the world frame and
// its known height; the returned map has exactly that height at the seed
// node. Islands (4-connected components of valid samples that share no
// equation) have no height relation to each other: only the island holding
// the seed is returned, the others are left NaN and counted in the report,
// or, with IslandPolicy::kReject, the call fails.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <string_view>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"

namespace pmd {

enum class Integrator {
  kTfli,  // Southwell trapezoid (traditional finite-difference LSI)
  kHfli,  // Li et al. 2013 higher-order finite differences
  kSli,   // Huang et al. 2017 spline-based LSI (not-a-knot cubic spline)
  kSlih,  // spline LSI with Hermite interpolation (paper eqs. 11-12)
};

// "tfli" | "hfli" | "sli" | "slih" (lower case). Error field "method".
Expected<Integrator> parse_integrator(std::string_view name);
const char* to_string(Integrator method);

enum class IslandPolicy {
  kSeedIsland,  // integrate the seed's island; other islands NaN, counted
  kReject,      // more than one island is an error (field "mask")
  kBridge,      // the other islands too, each with its piston from the seed
                // island's surface around it (a local quadratic), counted
};
Expected<IslandPolicy> parse_island_policy(std::string_view name);  // "seed" | "reject" | "bridge"
const char* to_string(IslandPolicy policy);

struct IntegrationOptions {
  Integrator method = Integrator::kSlih;
  // Seed point in the world frame (mm) and its known height (unit of the
  // grid spacing). The seed node is the grid node nearest the point; when
  // that node has no data, the nearest valid node within seed_snap_nodes
  // grid steps (Chebyshev distance) is used instead.
  double seed_x_mm = 0.0, seed_y_mm = 0.0, seed_z = 0.0;
  int seed_snap_nodes = 2;
  // No valid node within seed_snap_nodes either (a patterned wafer whose
  // centre die scatters): true = the seed moves to the nearest valid node
  // of the largest island, with the same height, and the report says so
  // (seed_moved); false = the error "seed".
  bool seed_fallback = true;
  IslandPolicy islands = IslandPolicy::kSeedIsland;
};

struct IntegrationReport {
  bool cache_hit = false;              // the factorization came from the cache
  int islands = 0;                     // 4-connected components of valid samples
  std::size_t samples_used = 0;        // heights returned (the seed's island and bridged ones)
  std::size_t samples_dropped = 0;     // valid samples of other islands (left NaN)
  int islands_bridged = 0;             // islands given a piston (IslandPolicy::kBridge)
  std::size_t samples_bridged = 0;     // their samples (counted in samples_used)
  std::size_t samples_partial = 0;     // only one of sx, sy finite (treated as no data)
  std::size_t equations = 0;           // height-difference equations in the seed island
  int seed_i = -1, seed_j = -1;        // node that carries the seed height
  bool seed_moved = false;             // the requested seed had no data near it (seed_fallback)
  double residual_rms = 0.0;           // RMS of (z_q - z_p - g) / h, slope units
  std::size_t factor_nonzeros = 0;     // nonzeros of the Cholesky factor used
  double factor_s = 0.0;               // mask analysis + assembly + factorization (0 on a hit)
  double solve_s = 0.0;                // right-hand side, solve, output
};

// How CHOLMOD factorizes the normal matrix. The default is the measured best
// on the 300 mm / 0.5 mm wafer grid (docs/integration.md): AMD ordering,
// supernodal (BLAS) factorization, then the factor converted to a packed
// simplicial LDL' whose triangular solves are faster than the supernodal
// ones for a single right-hand side.
struct FactorConfig {
  enum class Ordering { kCholmodDefault, kAmd, kMetis, kNesdis };
  enum class Kind {
    kSimplicial,               // simplicial factorization and solves
    kSupernodal,               // supernodal factorization and solves
    kSupernodalThenSimplicial  // supernodal factorization, simplicial solves
  };
  Ordering ordering = Ordering::kAmd;
  // Supernodal throughout: converting the factor for faster solves held
  // two copies of it at once, 51 MB more at 300 mm / 0.5 mm than pmdd's
  // memory budget allows (docs/integration.md "Performance").
  Kind kind = Kind::kSupernodal;
};

// Factorizations of the normal matrix keyed by (valid mask, dx, dy). Before
// a new factorization, the least recently used entries are let go while
// `capacity` or more remain or they hold more than `max_held_bytes`, so a
// new factor is made beside at most that much. Owns all CHOLMOD state; not
// copyable; not thread-safe (one cache per worker thread).
class IntegrationCache {
 public:
  explicit IntegrationCache(std::size_t capacity = 4, FactorConfig config = {},
                            std::size_t max_held_bytes = std::numeric_limits<std::size_t>::max());
  ~IntegrationCache();
  IntegrationCache(const IntegrationCache&) = delete;
  IntegrationCache& operator=(const IntegrationCache&) = delete;
  IntegrationCache(IntegrationCache&&) noexcept;
  IntegrationCache& operator=(IntegrationCache&&) noexcept;

  std::size_t size() const;
  std::size_t capacity() const;
  std::size_t hits() const;
  std::size_t misses() const;
  FactorConfig config() const;
  void clear();

  struct Impl;

 private:
  friend Expected<Map> integrate(const Map&, const Map&, const IntegrationOptions&, IntegrationCache*,
                                 IntegrationReport*);
  std::unique_ptr<Impl> impl_;
};

// sx = dz/dx, sy = dz/dy on the same grid (dimensionless). Returns heights on
// that grid, in the unit of the grid spacing, NaN outside the seed's island.
// Errors (field): "dx", "dy" spacing not positive; "slope_x" / "slope_y"
// wrong size, grids differ, or no usable sample; "seed" / "seed_z" /
// "seed_snap_nodes"; "method"; "mask" (several islands under kReject);
// "cholmod" (factorization failed).
Expected<Map> integrate(const Map& sx, const Map& sy, const IntegrationOptions& options,
                        IntegrationCache* cache = nullptr, IntegrationReport* report = nullptr);

// Uncertainty of the heights (docs/analysis.md "Uncertainty"): the 1-sigma
// of what integrate() returns when the slopes carry independent zero-mean
// noise of sigma_x, sigma_y per node, relative to the seed's height (as the
// heights are). The heights' noise is mostly of long wavelength (its
// variance grows as the log of the distance from the seed), so it is
// estimated on a grid `coarsen` times coarser (block means of the slopes,
// their noise the block's): `samples` realizations of that noise
// integrated with the same seed point (through `cache`, so each is a solve
// with the factorization already made; their RMS, the mean being known to
// be zero, relative uncertainty 1 / sqrt(2 samples)), interpolated to the
// grid, plus what the wavelengths between the two grids add at the node
// and at the seed: for white slope noise of variance s^2 per component on
// spacing h, the height variance of that band is h^2 ln(coarsen) s^2 /
// (2 pi) at each point (the spectrum s^2 h^2 / k^2 integrated over it).
// `coarsen` 1 integrates on the grid itself. The generator is seeded with
// `random_seed`: the same inputs give the same map. A node gets a sigma
// where both sigmas are finite and it is in the seed's island.
// Errors: those of integrate(); "samples" outside 1..64, "coarsen"
// outside 1..15 or even.
Expected<Map> height_sigma(const Map& sigma_x, const Map& sigma_y, const IntegrationOptions& options,
                           IntegrationCache* cache, int samples, int coarsen = 5, std::uint64_t random_seed = 1);

}  // namespace pmd
