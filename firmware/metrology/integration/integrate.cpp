#include "metrology/integration/integrate.hpp"

#include <cholmod.h>

#include <Eigen/Dense>

#include <algorithm>
#include <random>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstring>
#include <limits>
#include <new>
#include <string>
#include <vector>

#include "metrology/integration/stencils.hpp"
#include "metrology/integration/triangular.hpp"

namespace pmd {

// ---------------------------------------------------------------------------
// Names

Expected<Integrator> parse_integrator(std::string_view name) {
  if (name == "tfli") return Integrator::kTfli;
  if (name == "hfli") return Integrator::kHfli;
  if (name == "sli") return Integrator::kSli;
  if (name == "slih") return Integrator::kSlih;
  return invalid("method", "unknown integrator '" + std::string(name) + "' (expected tfli, hfli, sli or slih)");
}

const char* to_string(Integrator method) {
  switch (method) {
    case Integrator::kTfli: return "tfli";
    case Integrator::kHfli: return "hfli";
    case Integrator::kSli: return "sli";
    case Integrator::kSlih: return "slih";
  }
  return "unknown";
}

Expected<IslandPolicy> parse_island_policy(std::string_view name) {
  if (name == "seed") return IslandPolicy::kSeedIsland;
  if (name == "reject") return IslandPolicy::kReject;
  if (name == "bridge") return IslandPolicy::kBridge;
  return invalid("islands", "unknown island policy '" + std::string(name) + "' (expected seed, reject or bridge)");
}

const char* to_string(IslandPolicy policy) {
  switch (policy) {
    case IslandPolicy::kSeedIsland: return "seed";
    case IslandPolicy::kReject: return "reject";
    case IslandPolicy::kBridge: return "bridge";
  }
  return "unknown";
}

// ---------------------------------------------------------------------------
// Cache

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

std::uint64_t fnv1a(std::uint64_t h, const void* data, std::size_t n) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t k = 0; k < n; ++k) {
    h ^= p[k];
    h *= 1099511628211ULL;
  }
  return h;
}

std::uint64_t mask_hash(const std::vector<std::uint8_t>& valid, const Grid& g) {
  std::uint64_t h = 14695981039346656037ULL;
  h = fnv1a(h, &g.nx, sizeof g.nx);
  h = fnv1a(h, &g.ny, sizeof g.ny);
  h = fnv1a(h, &g.dx_mm, sizeof g.dx_mm);
  h = fnv1a(h, &g.dy_mm, sizeof g.dy_mm);
  // Eight mask bytes at a time (0/1 each), then the tail.
  std::size_t k = 0;
  for (; k + 8 <= valid.size(); k += 8) {
    std::uint64_t word;
    std::memcpy(&word, valid.data() + k, 8);
    h = (h ^ word) * 1099511628211ULL;
    h ^= h >> 29;
  }
  return fnv1a(h, valid.data() + k, valid.size() - k);
}

std::string cholmod_status_text(int status) {
  switch (status) {
    case CHOLMOD_NOT_INSTALLED: return "method not installed";
    case CHOLMOD_OUT_OF_MEMORY: return "out of memory";
    case CHOLMOD_TOO_LARGE: return "problem too large (integer overflow)";
    case CHOLMOD_INVALID: return "invalid input";
    case CHOLMOD_NOT_POSDEF: return "normal matrix not positive definite";
    case CHOLMOD_DSMALL: return "diagonal of the factor nearly zero";
    default: return "status " + std::to_string(status);
  }
}

// A CHOLMOD failure as an Error: memory that ran out in the form every
// allocation failure takes (is_out_of_memory), anything else numerical.
Error cholmod_error(int status, const std::string& what) {
  if (status == CHOLMOD_OUT_OF_MEMORY) return Error{ErrorCode::kInternal, "cholmod", "out of memory (" + what + ")"};
  return Error{ErrorCode::kNumerical, "cholmod", what + ": " + cholmod_status_text(status)};
}

}  // namespace

struct IntegrationCache::Impl {
  // Everything that depends on (mask, dx, dy) only.
  struct Entry {
    Grid grid;  // nx, ny, dx, dy matter; x0, y0 do not
    std::uint64_t hash = 0;
    std::vector<std::uint8_t> valid;       // both slopes finite
    std::vector<int> label;                // island per node, -1 = no data
    std::vector<std::size_t> island_size;  // samples per island
    std::vector<int> col;                  // unknown per node, -1 = no data or pinned
    int n = 0;                             // unknowns
    std::size_t lnz = 0;                   // nonzeros of L
    cholmod_factor* L = nullptr;
    cholmod_dense* B = nullptr;  // right-hand side, reused
    cholmod_dense* X = nullptr;  // solution and solve workspace, reused
    cholmod_dense* Y = nullptr;
    cholmod_dense* E = nullptr;
    // A supernodal L L' factor is solved by our own code (triangular.hpp),
    // with these two as its scratch; other factors by cholmod_solve2.
    bool own_solve = false;
    std::vector<double> solve_y, solve_w;
    std::uint64_t last_use = 0;
  };

  Impl(std::size_t cap, FactorConfig cfg, std::size_t max_held)
      : capacity(std::max<std::size_t>(cap, 1)), max_held_bytes(max_held), config(cfg) {
    cholmod_start(&common);
    common.print = 0;  // no output from CHOLMOD; errors come back as Status
    common.error_handler = nullptr;
    common.supernodal = config.kind == FactorConfig::Kind::kSimplicial ? CHOLMOD_SIMPLICIAL : CHOLMOD_SUPERNODAL;
    if (config.ordering != FactorConfig::Ordering::kCholmodDefault) {
      common.nmethods = 1;
      common.method[0].ordering = config.ordering == FactorConfig::Ordering::kAmd     ? CHOLMOD_AMD
                                  : config.ordering == FactorConfig::Ordering::kMetis ? CHOLMOD_METIS
                                                                                      : CHOLMOD_NESDIS;
      common.postorder = 1;
    }
  }
  ~Impl() {
    clear();
    cholmod_finish(&common);
  }
  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;

  void release(Entry& e) {
    if (e.L) cholmod_free_factor(&e.L, &common);
    if (e.B) cholmod_free_dense(&e.B, &common);
    if (e.X) cholmod_free_dense(&e.X, &common);
    if (e.Y) cholmod_free_dense(&e.Y, &common);
    if (e.E) cholmod_free_dense(&e.E, &common);
  }
  void clear() {
    for (auto& e : entries) release(*e);
    entries.clear();
  }

  Entry* find(const std::vector<std::uint8_t>& valid, const Grid& g, std::uint64_t hash) {
    for (auto& e : entries)
      if (e->hash == hash && e->grid.nx == g.nx && e->grid.ny == g.ny && e->grid.dx_mm == g.dx_mm &&
          e->grid.dy_mm == g.dy_mm && e->valid == valid) {
        e->last_use = ++tick;
        return e.get();
      }
    return nullptr;
  }

  // What an entry holds: the factor (about 12 bytes per nonzero of L: the
  // value and its row index), the four dense vectors and the per-node maps.
  static std::size_t bytes(const Entry& e) {
    const std::size_t nodes = e.valid.size();
    return e.lnz * (sizeof(double) + sizeof(int)) + 4 * static_cast<std::size_t>(e.n) * sizeof(double) +
           e.solve_w.size() * sizeof(double) + nodes * (sizeof(std::uint8_t) + 2 * sizeof(int));
  }

  // Before a factorization, not after it, so that a new factor is made
  // beside what is kept and nothing more: the least recently used entries
  // go while there are capacity or more, or while they hold more than
  // max_held_bytes. pmdd's worker keeps 64 MB: a 300 mm factor (120 MB),
  // used by every round of its wafer, goes when the uncertainty's coarse
  // grid is factorized, and the coarse one (3 MB) is all that stays.
  void make_room() {
    auto held = [&] {
      std::size_t b = 0;
      for (const auto& e : entries) b += bytes(*e);
      return b;
    };
    while (!entries.empty() && (entries.size() >= capacity || held() > max_held_bytes)) {
      auto lru = std::min_element(entries.begin(), entries.end(),
                                  [](const auto& a, const auto& b) { return a->last_use < b->last_use; });
      release(**lru);
      entries.erase(lru);
    }
  }

  Entry* insert(std::unique_ptr<Entry> e) {
    e->last_use = ++tick;
    entries.push_back(std::move(e));
    return entries.back().get();
  }

  cholmod_common common{};
  std::size_t capacity;
  std::size_t max_held_bytes;
  FactorConfig config;
  std::vector<std::unique_ptr<Entry>> entries;
  std::uint64_t tick = 0;
  std::size_t hits = 0, misses = 0;
  integration_detail::LineWorkspace lines;  // stencil memo and line scratch
  std::vector<double> gx, gy, zraw;         // per-solve scratch, kept to avoid page faults
};

IntegrationCache::IntegrationCache(std::size_t capacity, FactorConfig config, std::size_t max_held_bytes)
    : impl_(std::make_unique<Impl>(capacity, config, max_held_bytes)) {}
IntegrationCache::~IntegrationCache() = default;
IntegrationCache::IntegrationCache(IntegrationCache&&) noexcept = default;
IntegrationCache& IntegrationCache::operator=(IntegrationCache&&) noexcept = default;
std::size_t IntegrationCache::size() const { return impl_ ? impl_->entries.size() : 0; }
std::size_t IntegrationCache::capacity() const { return impl_ ? impl_->capacity : 0; }
std::size_t IntegrationCache::hits() const { return impl_ ? impl_->hits : 0; }
std::size_t IntegrationCache::misses() const { return impl_ ? impl_->misses : 0; }
FactorConfig IntegrationCache::config() const { return impl_ ? impl_->config : FactorConfig{}; }
void IntegrationCache::clear() {
  if (impl_) impl_->clear();
}

// ---------------------------------------------------------------------------
// Integration

namespace {

using Entry = IntegrationCache::Impl::Entry;

// 4-connected components of the valid samples, in node order; the first
// node of each island (lowest index) is the one pinned to zero in the solve.
void label_islands(Entry& e) {
  const int nx = e.grid.nx, ny = e.grid.ny;
  const std::size_t n = e.valid.size();
  e.label.assign(n, -1);
  e.island_size.clear();
  e.col.assign(n, -1);
  std::vector<std::size_t> stack;
  int unknowns = 0;
  for (std::size_t start = 0; start < n; ++start) {
    if (!e.valid[start] || e.label[start] >= 0) continue;
    const int id = static_cast<int>(e.island_size.size());
    std::size_t count = 0;
    e.label[start] = id;
    stack.push_back(start);
    while (!stack.empty()) {
      const std::size_t p = stack.back();
      stack.pop_back();
      ++count;
      const int i = static_cast<int>(p % static_cast<std::size_t>(nx));
      const int j = static_cast<int>(p / static_cast<std::size_t>(nx));
      auto visit = [&](std::size_t q) {
        if (e.valid[q] && e.label[q] < 0) {
          e.label[q] = id;
          stack.push_back(q);
        }
      };
      if (i > 0) visit(p - 1);
      if (i + 1 < nx) visit(p + 1);
      if (j > 0) visit(p - static_cast<std::size_t>(nx));
      if (j + 1 < ny) visit(p + static_cast<std::size_t>(nx));
    }
    e.island_size.push_back(count);
  }
  // Unknown numbering in node order, skipping each island's first node.
  std::vector<std::uint8_t> pinned_done(e.island_size.size(), 0);
  for (std::size_t p = 0; p < n; ++p) {
    const int id = e.label[p];
    if (id < 0) continue;
    if (!pinned_done[static_cast<std::size_t>(id)]) {
      pinned_done[static_cast<std::size_t>(id)] = 1;
      continue;
    }
    e.col[p] = unknowns++;
  }
  e.n = unknowns;
}

// Normal matrix D^T W D on the unknowns (upper triangle, CSC), factorized.
Status factorize(Entry& e, cholmod_common& c, FactorConfig::Kind kind) {
  const int nx = e.grid.nx;
  const double hmin = std::min(e.grid.dx_mm, e.grid.dy_mm);
  const double wx = (hmin / e.grid.dx_mm) * (hmin / e.grid.dx_mm);
  const double wy = (hmin / e.grid.dy_mm) * (hmin / e.grid.dy_mm);
  const std::size_t n_nodes = e.valid.size();
  if (e.n == 0) return Status::Ok();  // only single-sample islands: nothing to solve

  std::size_t nnz = 0;
  for (std::size_t p = 0; p < n_nodes; ++p) {
    if (e.col[p] < 0) continue;
    ++nnz;
    const int i = static_cast<int>(p % static_cast<std::size_t>(nx));
    if (i > 0 && e.col[p - 1] >= 0) ++nnz;
    if (p >= static_cast<std::size_t>(nx) && e.col[p - static_cast<std::size_t>(nx)] >= 0) ++nnz;
  }
  if (nnz > static_cast<std::size_t>(INT_MAX))
    return invalid("slope_x", "grid too large for the sparse solver (" + std::to_string(nnz) + " nonzeros)");

  const auto n = static_cast<std::size_t>(e.n);
  cholmod_sparse* A = cholmod_allocate_sparse(n, n, nnz, /*sorted=*/1, /*packed=*/1, /*stype=*/1, CHOLMOD_REAL, &c);
  if (!A) return cholmod_error(c.status, "allocate normal matrix");
  auto* Ap = static_cast<int*>(A->p);
  auto* Ai = static_cast<int*>(A->i);
  auto* Ax = static_cast<double*>(A->x);
  int k = 0;
  const int ny = e.grid.ny;
  for (std::size_t p = 0; p < n_nodes; ++p) {
    const int cp = e.col[p];
    if (cp < 0) continue;
    Ap[cp] = k;
    const int i = static_cast<int>(p % static_cast<std::size_t>(nx));
    const int j = static_cast<int>(p / static_cast<std::size_t>(nx));
    const std::size_t down = p - static_cast<std::size_t>(nx), up = p + static_cast<std::size_t>(nx);
    double diag = 0.0;
    if (j > 0 && e.valid[down]) {
      diag += wy;
      if (e.col[down] >= 0) {
        Ai[k] = e.col[down];
        Ax[k] = -wy;
        ++k;
      }
    }
    if (i > 0 && e.valid[p - 1]) {
      diag += wx;
      if (e.col[p - 1] >= 0) {
        Ai[k] = e.col[p - 1];
        Ax[k] = -wx;
        ++k;
      }
    }
    if (i + 1 < nx && e.valid[p + 1]) diag += wx;
    if (j + 1 < ny && e.valid[up]) diag += wy;
    Ai[k] = cp;
    Ax[k] = diag;
    ++k;
  }
  Ap[e.n] = k;

  cholmod_factor* L = cholmod_analyze(A, &c);
  if (L) cholmod_factorize(A, L, &c);
  if (L && c.status == CHOLMOD_OK && L->is_super && kind == FactorConfig::Kind::kSupernodalThenSimplicial) {
    // Simplicial LL' first (the supported conversion), prune the explicit
    // zeros of relaxed supernodal amalgamation, then LDL' for the solves.
    cholmod_change_factor(CHOLMOD_REAL, /*to_ll=*/1, /*to_super=*/0, /*to_packed=*/1, /*to_monotonic=*/1, L, &c);
    if (c.status == CHOLMOD_OK) cholmod_resymbol(A, nullptr, 0, /*pack=*/1, L, &c);
    if (c.status == CHOLMOD_OK) cholmod_change_factor(CHOLMOD_REAL, 0, 0, 1, 1, L, &c);
  }
  const int status = c.status;
  cholmod_free_sparse(&A, &c);
  if (!L || status != CHOLMOD_OK) {
    if (L) cholmod_free_factor(&L, &c);
    return cholmod_error(status, "factorize normal matrix");
  }
  e.L = L;
  e.lnz = static_cast<std::size_t>(c.lnz);
  e.B = cholmod_zeros(n, 1, CHOLMOD_REAL, &c);
  if (!e.B) return cholmod_error(c.status, "allocate right-hand side");
  e.own_solve = L->is_super && L->is_ll && L->xtype == CHOLMOD_REAL && L->itype == CHOLMOD_INT;
  if (e.own_solve) {
    e.solve_y.resize(n);
    e.solve_w.resize(integration_detail::max_supernode_rows(integration_detail::supernodal_view(*L)));
  }
  return Status::Ok();
}

struct Seed {
  std::size_t node = 0;
  int i = 0, j = 0;
  bool pending = false;  // no data near the requested point: resolved once the islands are known
};

Expected<Seed> find_seed(const Grid& g, const std::vector<std::uint8_t>& valid, const IntegrationOptions& o) {
  if (!std::isfinite(o.seed_x_mm) || !std::isfinite(o.seed_y_mm))
    return invalid("seed", "seed coordinates must be finite");
  if (o.seed_snap_nodes < 0) return invalid("seed_snap_nodes", "must be >= 0");
  const double fi = (o.seed_x_mm - g.x0_mm) / g.dx_mm;
  const double fj = (o.seed_y_mm - g.y0_mm) / g.dy_mm;
  // Appended, not `"(" + std::string&&`: that form trips GCC 12's -Wrestrict
  // false positive at -O3 (GCC bug 105329).
  auto where = [&] {
    std::string s("(");
    s.append(std::to_string(o.seed_x_mm)).append(", ").append(std::to_string(o.seed_y_mm)).append(") mm");
    return s;
  };
  if (!(fi >= -0.5 && fi <= g.nx - 0.5 && fj >= -0.5 && fj <= g.ny - 0.5))
    return invalid("seed", where() + " lies outside the grid [" + std::to_string(g.x(0)) + ", " +
                               std::to_string(g.x(g.nx - 1)) + "] x [" + std::to_string(g.y(0)) + ", " +
                               std::to_string(g.y(g.ny - 1)) + "] mm");
  const int i0 = std::clamp(static_cast<int>(std::lround(fi)), 0, g.nx - 1);
  const int j0 = std::clamp(static_cast<int>(std::lround(fj)), 0, g.ny - 1);
  if (valid[g.index(i0, j0)]) return Seed{g.index(i0, j0), i0, j0};
  const int r = o.seed_snap_nodes;
  double best = INFINITY;
  Seed s;
  for (int j = std::max(0, j0 - r); j <= std::min(g.ny - 1, j0 + r); ++j)
    for (int i = std::max(0, i0 - r); i <= std::min(g.nx - 1, i0 + r); ++i) {
      if (!valid[g.index(i, j)]) continue;
      const double d = std::hypot(g.x(i) - o.seed_x_mm, g.y(j) - o.seed_y_mm);
      if (d < best) {
        best = d;
        s = {g.index(i, j), i, j};
      }
    }
  if (!std::isfinite(best)) {
    if (o.seed_fallback) return Seed{0, i0, j0, true};
    return invalid("seed", where() + " is outside the valid data: no sample within " + std::to_string(r) +
                               " nodes of node (" + std::to_string(i0) + ", " + std::to_string(j0) + ")");
  }
  return s;
}

// The node of the largest island nearest the requested node (ties: the
// lowest index). The largest island carries the most of the wafer: the one
// a seed there makes a height map of.
Seed nearest_in_largest_island(const Grid& g, const std::vector<int>& label, const std::vector<std::size_t>& sizes,
                               const Seed& requested) {
  const int largest =
      static_cast<int>(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());
  Seed best = requested;
  double best_d2 = INFINITY;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const std::size_t p = g.index(i, j);
      if (label[p] != largest) continue;
      const double di = i - requested.i, dj = j - requested.j;
      const double d2 = di * di * g.dx_mm * g.dx_mm + dj * dj * g.dy_mm * g.dy_mm;
      if (d2 < best_d2) {
        best_d2 = d2;
        best = Seed{p, i, j, false};
      }
    }
  return best;
}

// Height differences for every valid neighbour pair: gx[p] for (p, p+1),
// gy[p] for (p, p+nx); NaN where there is no pair.
void height_differences(const Map& sx, const Map& sy, const std::vector<std::uint8_t>& valid, Integrator method,
                        integration_detail::LineWorkspace& ws, std::vector<double>& gx, std::vector<double>& gy) {
  const Grid& g = sx.grid;
  const std::size_t nx = static_cast<std::size_t>(g.nx), ny = static_cast<std::size_t>(g.ny);
  gx.assign(g.size(), kNaN);
  gy.assign(g.size(), kNaN);
  if (method == Integrator::kSlih) {
    // Whole-map derivative passes in memory order, then the Hermite integral.
    std::vector<double>& dx = ws.line;
    std::vector<double>& dy = ws.out;
    dx.resize(g.size());
    dy.resize(g.size());
    integration_detail::slih_derivatives(sx.v, valid, g.nx, g.ny, false, dx, ws);
    integration_detail::slih_derivatives(sy.v, valid, g.nx, g.ny, true, dy, ws);
    const double* a = sx.v.data();
    const double* b = sy.v.data();
    for (std::size_t p = 0; p < g.size(); ++p) {
      if (!valid[p]) continue;
      if ((p + 1) % nx != 0 && valid[p + 1]) gx[p] = g.dx_mm * (0.5 * (a[p] + a[p + 1]) + (dx[p] - dx[p + 1]) / 12.0);
      if (p + nx < g.size() && valid[p + nx])
        gy[p] = g.dy_mm * (0.5 * (b[p] + b[p + nx]) + (dy[p] - dy[p + nx]) / 12.0);
    }
    return;
  }
  for (std::size_t j = 0; j < ny; ++j) {
    const std::size_t row = j * nx;
    integration_detail::line_differences(method, std::span<const double>(sx.v.data() + row, nx),
                                         std::span<const std::uint8_t>(valid.data() + row, nx), g.dx_mm,
                                         std::span<double>(gx.data() + row, nx - 1), ws);
  }
  ws.line.resize(ny);
  ws.valid.resize(ny);
  ws.out.resize(ny - 1);
  for (std::size_t i = 0; i < nx; ++i) {
    for (std::size_t q = 0; q < ny; ++q) {
      ws.line[q] = sy.v[q * nx + i];
      ws.valid[q] = valid[q * nx + i];
    }
    integration_detail::line_differences(method, ws.line, ws.valid, g.dy_mm, ws.out, ws);
    for (std::size_t q = 0; q + 1 < ny; ++q) gy[q * nx + i] = ws.out[q];
  }
}

// IslandPolicy::kBridge: the piston of every island other than the seed's,
// from the seed island's surface around it. A local quadratic is fitted to
// the seed island's heights within kBridgeReachMm of the island's bounding
// box (twice that, then four times, when too few nodes lie there), and the
// island is shifted so that its mean height is the fit's mean over its
// nodes. Its shape stays its own; only the constant comes from outside, and
// over a gap of a street or two a wafer's surface is a quadratic to well
// under the height noise (docs/integration.md "Islands").
constexpr double kBridgeReachMm = 10.0;
constexpr std::size_t kBridgeMinNodes = 24;

void bridge_islands(const Grid& g, const std::vector<int>& label, int seed_island, const std::vector<double>& zraw,
                    std::vector<double>& offset, IntegrationReport& rep) {
  struct Box {
    int i0 = std::numeric_limits<int>::max(), j0 = std::numeric_limits<int>::max(), i1 = -1, j1 = -1;
    std::size_t n = 0;
  };
  std::vector<Box> box(offset.size());
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const int l = label[g.index(i, j)];
      if (l < 0 || l == seed_island) continue;
      Box& b = box[static_cast<std::size_t>(l)];
      b.i0 = std::min(b.i0, i), b.j0 = std::min(b.j0, j), b.i1 = std::max(b.i1, i), b.j1 = std::max(b.j1, j);
      ++b.n;
    }
  const double z0 = offset[static_cast<std::size_t>(seed_island)];
  for (std::size_t l = 0; l < box.size(); ++l) {
    const Box& b = box[l];
    if (b.n == 0) continue;
    const double cx = 0.5 * (g.x(b.i0) + g.x(b.i1)), cy = 0.5 * (g.y(b.j0) + g.y(b.j1));
    for (double reach = kBridgeReachMm; reach <= 4 * kBridgeReachMm && !std::isfinite(offset[l]); reach *= 2) {
      const int ri = static_cast<int>(std::ceil(reach / g.dx_mm)), rj = static_cast<int>(std::ceil(reach / g.dy_mm));
      const double scale = 1.0 / (reach + 0.5 * std::max(g.x(b.i1) - g.x(b.i0), g.y(b.j1) - g.y(b.j0)));
      Eigen::Matrix<double, 6, 6> M = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> r = Eigen::Matrix<double, 6, 1>::Zero();
      std::size_t n = 0;
      auto basis = [&](int i, int j) {
        const double x = (g.x(i) - cx) * scale, y = (g.y(j) - cy) * scale;
        return Eigen::Matrix<double, 6, 1>(1, x, y, x * x, x * y, y * y);
      };
      for (int j = std::max(0, b.j0 - rj); j <= std::min(g.ny - 1, b.j1 + rj); ++j)
        for (int i = std::max(0, b.i0 - ri); i <= std::min(g.nx - 1, b.i1 + ri); ++i) {
          const std::size_t p = g.index(i, j);
          if (label[p] != seed_island) continue;
          const Eigen::Matrix<double, 6, 1> a = basis(i, j);
          M.selfadjointView<Eigen::Lower>().rankUpdate(a);
          r += a * (zraw[p] + z0);
          ++n;
        }
      if (n < kBridgeMinNodes) continue;
      const Eigen::Matrix<double, 6, 6> Ms = M.selfadjointView<Eigen::Lower>();
      const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(Ms);
      if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) continue;
      const Eigen::Matrix<double, 6, 1> c = ldlt.solve(r);
      if (!c.allFinite()) continue;
      double sum = 0;
      for (int j = b.j0; j <= b.j1; ++j)
        for (int i = b.i0; i <= b.i1; ++i) {
          const std::size_t p = g.index(i, j);
          if (label[p] == static_cast<int>(l)) sum += c.dot(basis(i, j)) - zraw[p];
        }
      offset[l] = sum / static_cast<double>(b.n);
      ++rep.islands_bridged;
      rep.samples_bridged += b.n;
    }
  }
}

Expected<Map> integrate_impl(const Map& sx, const Map& sy, const IntegrationOptions& o, IntegrationCache::Impl& cache,
                             IntegrationReport& rep) {
  const Grid& g = sx.grid;
  // --- input checks, each naming its field
  if (!(std::isfinite(g.dx_mm) && g.dx_mm > 0))
    return invalid("dx", "grid spacing must be > 0 (got " + std::to_string(g.dx_mm) + ")");
  if (!(std::isfinite(g.dy_mm) && g.dy_mm > 0))
    return invalid("dy", "grid spacing must be > 0 (got " + std::to_string(g.dy_mm) + ")");
  if (g.nx <= 0 || g.ny <= 0 || sx.v.size() != g.size())
    return invalid("slope_x", "map holds " + std::to_string(sx.v.size()) + " values for a " + std::to_string(g.nx) +
                                  " x " + std::to_string(g.ny) + " grid");
  if (!same_grid(sy.grid, g, 0.0) || sy.v.size() != g.size())
    return invalid("slope_y", "grid " + std::to_string(sy.grid.nx) + " x " + std::to_string(sy.grid.ny) +
                                  " (" + std::to_string(sy.v.size()) + " values) differs from slope_x grid " +
                                  std::to_string(g.nx) + " x " + std::to_string(g.ny));
  switch (o.method) {
    case Integrator::kTfli:
    case Integrator::kHfli:
    case Integrator::kSli:
    case Integrator::kSlih: break;
    default: return invalid("method", "unknown integrator value " + std::to_string(static_cast<int>(o.method)));
  }
  if (o.islands != IslandPolicy::kSeedIsland && o.islands != IslandPolicy::kReject && o.islands != IslandPolicy::kBridge)
    return invalid("islands", "unknown island policy value " + std::to_string(static_cast<int>(o.islands)));
  if (!std::isfinite(o.seed_z)) return invalid("seed_z", "seed height must be finite");

  const auto t_factor = Clock::now();
  std::vector<std::uint8_t> valid(g.size());
  std::size_t n_valid = 0, n_x = 0, n_y = 0;
  for (std::size_t p = 0; p < g.size(); ++p) {
    const bool fx = std::isfinite(sx.v[p]), fy = std::isfinite(sy.v[p]);
    n_x += fx;
    n_y += fy;
    valid[p] = static_cast<std::uint8_t>(fx && fy);
    n_valid += valid[p];
    rep.samples_partial += fx != fy;
  }
  if (n_x == 0) return invalid("slope_x", "no finite slope sample");
  if (n_y == 0) return invalid("slope_y", "no finite slope sample");
  if (n_valid == 0) return invalid("slope_y", "no sample where both slope_x and slope_y are finite");

  auto found = find_seed(g, valid, o);
  if (!found) return found.error();
  Seed seed = *found;

  const std::uint64_t hash = mask_hash(valid, g);
  Entry* e = cache.find(valid, g, hash);
  std::unique_ptr<Entry> fresh;
  if (e) {
    rep.cache_hit = true;
    ++cache.hits;
  } else {
    fresh = std::make_unique<Entry>();
    fresh->grid = g;
    fresh->hash = hash;
    fresh->valid = std::move(valid);
    label_islands(*fresh);
    e = fresh.get();
  }
  rep.islands = static_cast<int>(e->island_size.size());
  if (o.islands == IslandPolicy::kReject && rep.islands > 1) {
    std::string sizes;
    std::vector<std::size_t> sorted = e->island_size;
    std::sort(sorted.rbegin(), sorted.rend());
    for (std::size_t k = 0; k < std::min<std::size_t>(sorted.size(), 5); ++k)
      sizes += (k ? ", " : "") + std::to_string(sorted[k]);
    if (sorted.size() > 5) sizes += ", ...";
    return Error{ErrorCode::kDegenerate, "mask",
                 std::to_string(rep.islands) + " disconnected islands of valid samples (sizes " + sizes +
                     "); their relative heights are undetermined and the island policy is 'reject'"};
  }
  if (fresh) {
    ++cache.misses;
    cache.make_room();
    if (Status st = factorize(*fresh, cache.common, cache.config.kind); !st) {
      cache.release(*fresh);
      return st.error();
    }
    e = cache.insert(std::move(fresh));
    rep.factor_s = seconds_since(t_factor);
  }

  // --- right-hand side and solve (a cache hit also pays the mask check)
  const auto t_solve = rep.cache_hit ? t_factor : Clock::now();
  std::vector<double>& gx = cache.gx;
  std::vector<double>& gy = cache.gy;
  height_differences(sx, sy, e->valid, o.method, cache.lines, gx, gy);
  const std::size_t nx = static_cast<std::size_t>(g.nx);
  const double hmin = std::min(g.dx_mm, g.dy_mm);
  const double wx = (hmin / g.dx_mm) * (hmin / g.dx_mm);
  const double wy = (hmin / g.dy_mm) * (hmin / g.dy_mm);
  std::vector<double>& zraw = cache.zraw;
  zraw.assign(g.size(), 0.0);
  if (e->n > 0) {
    auto* b = static_cast<double*>(e->B->x);
    std::fill(b, b + e->n, 0.0);
    for (std::size_t p = 0; p < g.size(); ++p) {
      if (std::isfinite(gx[p])) {
        if (e->col[p] >= 0) b[e->col[p]] -= wx * gx[p];
        if (e->col[p + 1] >= 0) b[e->col[p + 1]] += wx * gx[p];
      }
      if (std::isfinite(gy[p])) {
        if (e->col[p] >= 0) b[e->col[p]] -= wy * gy[p];
        if (e->col[p + nx] >= 0) b[e->col[p + nx]] += wy * gy[p];
      }
    }
    const double* x = b;
    if (e->own_solve) {
      integration_detail::solve_supernodal(integration_detail::supernodal_view(*e->L), b, b, e->solve_y.data(),
                                           e->solve_w.data());
    } else {
      if (!cholmod_solve2(CHOLMOD_A, e->L, e->B, nullptr, &e->X, nullptr, &e->Y, &e->E, &cache.common))
        return cholmod_error(cache.common.status, "solve");
      x = static_cast<const double*>(e->X->x);
    }
    for (std::size_t p = 0; p < g.size(); ++p)
      if (e->col[p] >= 0) zraw[p] = x[e->col[p]];
  }

  // --- anchor the seed island; bridge the others (kBridge) or drop them
  if (seed.pending) {
    seed = nearest_in_largest_island(g, e->label, e->island_size, seed);
    rep.seed_moved = true;
  }
  const int island = e->label[seed.node];
  std::vector<double> offset(e->island_size.size(), kNaN);
  offset[static_cast<std::size_t>(island)] = o.seed_z - zraw[seed.node];
  if (o.islands == IslandPolicy::kBridge && offset.size() > 1) bridge_islands(g, e->label, island, zraw, offset, rep);
  Map out(g);
  double rss = 0.0;
  std::size_t used = 0, eqs = 0;
  for (std::size_t p = 0; p < g.size(); ++p) {
    const int l = e->label[p];
    if (l < 0 || !std::isfinite(offset[static_cast<std::size_t>(l)])) continue;
    ++used;
    out.v[p] = zraw[p] + offset[static_cast<std::size_t>(l)];
    if (std::isfinite(gx[p])) {
      const double r = (zraw[p + 1] - zraw[p] - gx[p]) / g.dx_mm;
      rss += r * r;
      ++eqs;
    }
    if (std::isfinite(gy[p])) {
      const double r = (zraw[p + nx] - zraw[p] - gy[p]) / g.dy_mm;
      rss += r * r;
      ++eqs;
    }
  }
  out.v[seed.node] = o.seed_z;
  rep.seed_i = seed.i;
  rep.seed_j = seed.j;
  rep.samples_used = used;
  rep.samples_dropped = n_valid - used;
  rep.equations = eqs;
  rep.factor_nonzeros = e->lnz;
  rep.residual_rms = eqs ? std::sqrt(rss / static_cast<double>(eqs)) : 0.0;
  rep.solve_s = seconds_since(t_solve);
  return out;
}

}  // namespace

Expected<Map> integrate(const Map& sx, const Map& sy, const IntegrationOptions& options, IntegrationCache* cache,
                        IntegrationReport* report) {
  IntegrationReport local_report;
  IntegrationReport& rep = report ? *report : local_report;
  rep = IntegrationReport{};
  try {
    if (cache && cache->impl_) return integrate_impl(sx, sy, options, *cache->impl_, rep);
    IntegrationCache::Impl scratch(1, FactorConfig{}, 0);
    return integrate_impl(sx, sy, options, scratch, rep);
  } catch (const std::bad_alloc&) {
    return Error{ErrorCode::kInternal, "slope_x", "out of memory while integrating a " + std::to_string(sx.grid.nx) +
                                                      " x " + std::to_string(sx.grid.ny) + " grid"};
  }
}

namespace {

// The RMS over `samples` integrations of independent slope noise of the
// given sigmas (NaN = no node), on their own grid.
Expected<Map> monte_carlo_height_sigma(const Map& sigma_x, const Map& sigma_y, const IntegrationOptions& o,
                                       IntegrationCache* cache, int samples, std::uint64_t random_seed) {
  std::mt19937_64 rng(random_seed);
  std::normal_distribution<double> normal;
  Map nx(sigma_x.grid), ny(sigma_x.grid), sum2(sigma_x.grid);
  for (int s = 0; s < samples; ++s) {
    for (std::size_t k = 0; k < sigma_x.v.size(); ++k) {
      const double a = sigma_x.v[k], b = sigma_y.v[k];
      const bool ok = std::isfinite(a) && std::isfinite(b);
      const double za = normal(rng), zb = normal(rng);  // drawn for every node: the sequence does not depend on the mask
      nx.v[k] = ok ? a * za : kNaN;
      ny.v[k] = ok ? b * zb : kNaN;
    }
    PMD_TRY_ASSIGN(Map z, integrate(nx, ny, o, cache));
    for (std::size_t k = 0; k < z.v.size(); ++k) {
      if (s == 0) sum2.v[k] = std::isfinite(z.v[k]) ? 0.0 : kNaN;
      if (std::isfinite(z.v[k])) sum2.v[k] += z.v[k] * z.v[k];
    }
  }
  for (double& v : sum2.v)
    if (std::isfinite(v)) v = v / samples;  // a variance
  return sum2;
}

}  // namespace

Expected<Map> height_sigma(const Map& sigma_x, const Map& sigma_y, const IntegrationOptions& options,
                           IntegrationCache* cache, int samples, int coarsen, std::uint64_t random_seed) {
  if (samples < 1 || samples > 64) return invalid("samples", "must be 1..64 (got " + std::to_string(samples) + ")");
  if (coarsen < 1 || coarsen > 15 || coarsen % 2 == 0) return invalid("coarsen", "must be odd and 1..15 (got " + std::to_string(coarsen) + ")");
  if (sigma_y.v.size() != sigma_x.v.size() || sigma_x.v.size() != sigma_x.grid.size())
    return invalid("slope_y", "sigma maps differ in size");
  IntegrationOptions o = options;
  o.seed_z = 0.0;
  const Grid& g = sigma_x.grid;
  if (coarsen == 1) {
    PMD_TRY_ASSIGN(Map var, monte_carlo_height_sigma(sigma_x, sigma_y, o, cache, samples, random_seed));
    for (double& v : var.v) v = std::sqrt(v);
    return var;
  }
  // Block means: coarse node (I, J) is the centre of fine nodes
  // [c I, c I + c - 1] x [c J, c J + c - 1]; a block needs a quarter of its
  // nodes (a lone rim node does not make a coarse one).
  const int c = coarsen, h = c / 2;
  Grid cg{g.x0_mm + h * g.dx_mm, g.y0_mm + h * g.dy_mm, c * g.dx_mm, c * g.dy_mm, (g.nx + c - 1) / c, (g.ny + c - 1) / c};
  Map cx(cg), cy(cg);
  for (int J = 0; J < cg.ny; ++J)
    for (int I = 0; I < cg.nx; ++I) {
      double vx = 0, vy = 0;
      int n = 0;
      for (int j = c * J; j < std::min(g.ny, c * J + c); ++j)
        for (int i = c * I; i < std::min(g.nx, c * I + c); ++i) {
          const std::size_t k = g.index(i, j);
          if (!std::isfinite(sigma_x.v[k]) || !std::isfinite(sigma_y.v[k])) continue;
          vx += sigma_x.v[k] * sigma_x.v[k];
          vy += sigma_y.v[k] * sigma_y.v[k];
          ++n;
        }
      if (4 * n < c * c) continue;
      cx.v[cg.index(I, J)] = std::sqrt(vx) / n;
      cy.v[cg.index(I, J)] = std::sqrt(vy) / n;
    }
  // The fine seed node, as integrate() picks it; the caller's nodes are
  // the seed's island already (the heights'), so a seed that must move
  // goes to the nearest node with data.
  std::vector<std::uint8_t> valid(g.size());
  for (std::size_t k = 0; k < g.size(); ++k) valid[k] = std::isfinite(sigma_x.v[k]) && std::isfinite(sigma_y.v[k]);
  PMD_TRY_ASSIGN(Seed seed, find_seed(g, valid, o));
  if (seed.pending) {
    double best = INFINITY;
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i)
        if (valid[g.index(i, j)]) {
          const double d = std::hypot(g.x(i) - o.seed_x_mm, g.y(j) - o.seed_y_mm);
          if (d < best) best = d, seed = Seed{g.index(i, j), i, j};
        }
  }
  IntegrationOptions oc = o;
  oc.seed_x_mm = g.x(seed.i);
  oc.seed_y_mm = g.y(seed.j);
  PMD_TRY_ASSIGN(const Map cvar, monte_carlo_height_sigma(cx, cy, oc, cache, samples, random_seed));
  // Back on the grid: bilinear between the valid coarse nodes around a
  // node, else the nearest valid one within two coarse steps.
  const double band = g.dx_mm * g.dy_mm * std::log(static_cast<double>(c)) / (2.0 * 3.14159265358979323846);
  auto local = [&](std::size_t k) { return band * 0.5 * (sigma_x.v[k] * sigma_x.v[k] + sigma_y.v[k] * sigma_y.v[k]); };
  const double seed_local = local(seed.node);
  Map out(g);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const std::size_t k = g.index(i, j);
      if (!valid[k]) continue;
      const double fi = static_cast<double>(i - h) / c, fj = static_cast<double>(j - h) / c;
      const int I0 = static_cast<int>(std::floor(fi)), J0 = static_cast<int>(std::floor(fj));
      const double ti = fi - I0, tj = fj - J0;
      double w = 0, acc = 0;
      for (int b = 0; b < 2; ++b)
        for (int a = 0; a < 2; ++a) {
          const int I = I0 + a, J = J0 + b;
          if (I < 0 || J < 0 || I >= cg.nx || J >= cg.ny) continue;
          const double v = cvar.v[cg.index(I, J)];
          if (!std::isfinite(v)) continue;
          const double wt = (a ? ti : 1 - ti) * (b ? tj : 1 - tj);
          w += wt;
          acc += wt * v;
        }
      double var = w > 1e-9 ? acc / w : kNaN;
      if (!std::isfinite(var)) {
        double best = INFINITY;
        const int Ic = static_cast<int>(std::lround(fi)), Jc = static_cast<int>(std::lround(fj));
        for (int J = std::max(0, Jc - 2); J <= std::min(cg.ny - 1, Jc + 2); ++J)
          for (int I = std::max(0, Ic - 2); I <= std::min(cg.nx - 1, Ic + 2); ++I) {
            const double v = cvar.v[cg.index(I, J)];
            const double d = std::hypot(I - fi, J - fj);
            if (std::isfinite(v) && d < best) best = d, var = v;
          }
      }
      if (!std::isfinite(var)) continue;
      out.v[k] = std::sqrt(var + local(k) + seed_local);
    }
  out.v[seed.node] = 0.0;  // its height is the seed's, exactly
  return out;
}

}  // namespace pmd
