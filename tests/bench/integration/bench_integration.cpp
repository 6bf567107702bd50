// SLIH integration of a 300 mm wafer at 0.5 mm (601 x 601 grid, ~283k valid
// nodes): first solve (mask analysis + factorization + solve) and cached
// solve, next to a memory-bandwidth baseline measured in the same run (read
// both slope maps, write one map). Each benchmark reports x_baseline, its
// time per iteration divided by the baseline's.
//
//   build/<dir>/tests/bench/integration/bench_integration
//       --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <vector>

#include "metrology/integration/integrate.hpp"

#include "bench_main.hpp"

namespace pmd {
namespace {

struct Wafer {
  Map sx, sy;
  std::size_t valid = 0;
};

// Bowed, slightly saddled wafer with a mid-frequency print-through ripple;
// 150 mm radius, a 1 mm notch at -y and two 5 mm holes (lift pins).
const Wafer& wafer() {
  static const Wafer w = [] {
    const Grid g = Grid::centered(300.0, 0.5);
    Wafer out{Map(g), Map(g), 0};
    constexpr double kRc = 40000.0, kSaddle = 2e-6, kA = 2e-4, kL = 10.0;
    const double k = 2.0 * std::numbers::pi / kL;
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double x = g.x(i), y = g.y(j);
        const bool inside = std::hypot(x, y) <= 150.0;
        const bool notch = std::abs(x) < 1.0 - (y + 150.0) && y < -149.0;
        const bool hole = std::hypot(x - 60.0, y) < 2.5 || std::hypot(x + 30.0, y + 52.0) < 2.5;
        if (!inside || notch || hole) continue;
        out.sx(i, j) = x / kRc + 2.0 * kSaddle * x + kA * k * std::cos(k * x) * std::sin(k * y);
        out.sy(i, j) = y / kRc - 2.0 * kSaddle * y + kA * k * std::sin(k * x) * std::cos(k * y);
        ++out.valid;
      }
    return out;
  }();
  return w;
}

// The floor any per-node pass over the maps pays: read sx and sy, write z.
void bandwidth_pass(const Map& a, const Map& b, Map& out) {
  const std::size_t n = a.v.size();
  const double* pa = a.v.data();
  const double* pb = b.v.data();
  double* po = out.v.data();
  for (std::size_t p = 0; p < n; ++p) po[p] = pa[p] + pb[p];
  benchmark::DoNotOptimize(po);
  benchmark::ClobberMemory();
}

double baseline_seconds() {
  static const double t = [] {
    const Wafer& w = wafer();
    Map out(w.sx.grid);
    std::vector<double> times;
    for (int r = 0; r < 200; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      bandwidth_pass(w.sx, w.sy, out);
      times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    std::nth_element(times.begin(), times.begin() + 100, times.end());
    return times[100];
  }();
  return t;
}

void report(benchmark::State& state, double seconds, std::int64_t iters, const IntegrationReport& rep) {
  state.counters["x_baseline"] = seconds / static_cast<double>(iters) / baseline_seconds();
  state.counters["nodes"] = static_cast<double>(rep.samples_used);
  state.counters["factor_ms"] = 1e3 * rep.factor_s;
  state.counters["solve_ms"] = 1e3 * rep.solve_s;
  state.counters["nnz_L_M"] = static_cast<double>(rep.factor_nonzeros) * 1e-6;
}

void BM_Baseline_ReadTwoWriteOne(benchmark::State& state) {
  const Wafer& w = wafer();
  Map out(w.sx.grid);
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) bandwidth_pass(w.sx, w.sy, out);
  state.counters["x_baseline"] =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() /
      static_cast<double>(state.iterations()) / baseline_seconds();
  state.counters["nodes"] = static_cast<double>(w.valid);
}

FactorConfig config_of(const benchmark::State& state) {
  FactorConfig c;
  c.ordering = static_cast<FactorConfig::Ordering>(state.range(0));
  c.kind = static_cast<FactorConfig::Kind>(state.range(1));
  return c;
}

void label(benchmark::State& state, Integrator m) {
  static const char* kOrder[] = {"cholmod-default", "amd", "metis", "nesdis"};
  static const char* kKind[] = {"simplicial", "supernodal", "supernodal+simplicial-solve"};
  state.SetLabel(std::string(to_string(m)) + " " + kOrder[state.range(0)] + " " + kKind[state.range(1)]);
}

void BM_FirstSolve(benchmark::State& state) {
  const Wafer& w = wafer();
  const FactorConfig cfg = config_of(state);
  IntegrationOptions o;  // SLIH, seed at the wafer centre
  IntegrationReport rep;
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    IntegrationCache cache(1, cfg);
    auto z = integrate(w.sx, w.sy, o, &cache, &rep);
    if (!z.ok()) state.SkipWithError(z.error().message().c_str());
    benchmark::DoNotOptimize(z);
  }
  report(state, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), state.iterations(), rep);
  label(state, o.method);
}

void BM_CachedSolve(benchmark::State& state) {
  const Wafer& w = wafer();
  IntegrationCache cache(1, config_of(state));
  IntegrationOptions o;
  o.method = static_cast<Integrator>(state.range(2));
  IntegrationReport rep;
  if (auto z = integrate(w.sx, w.sy, o, &cache, &rep); !z.ok()) {
    state.SkipWithError(z.error().message().c_str());
    return;
  }
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    auto z = integrate(w.sx, w.sy, o, &cache, &rep);
    if (!z.ok() || !rep.cache_hit) state.SkipWithError("cache miss");
    benchmark::DoNotOptimize(z);
  }
  report(state, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), state.iterations(), rep);
  label(state, o.method);
}

constexpr int kSlih = static_cast<int>(Integrator::kSlih);
constexpr int kDefault = static_cast<int>(FactorConfig::Ordering::kCholmodDefault);
constexpr int kAmd = static_cast<int>(FactorConfig::Ordering::kAmd);
constexpr int kMetis = static_cast<int>(FactorConfig::Ordering::kMetis);
constexpr int kNesdis = static_cast<int>(FactorConfig::Ordering::kNesdis);
constexpr int kSimp = static_cast<int>(FactorConfig::Kind::kSimplicial);
constexpr int kSuper = static_cast<int>(FactorConfig::Kind::kSupernodal);
constexpr int kMixed = static_cast<int>(FactorConfig::Kind::kSupernodalThenSimplicial);

BENCHMARK(BM_Baseline_ReadTwoWriteOne)->Unit(benchmark::kMillisecond);
// The shipped configuration (FactorConfig{}) first, then the alternatives.
BENCHMARK(BM_FirstSolve)->Unit(benchmark::kMillisecond)->Args({kAmd, kSuper});
BENCHMARK(BM_CachedSolve)->Unit(benchmark::kMillisecond)->Args({kAmd, kSuper, kSlih});
BENCHMARK(BM_Baseline_ReadTwoWriteOne)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FirstSolve)
    ->Unit(benchmark::kMillisecond)
    ->Args({kAmd, kSimp})
    ->Args({kAmd, kMixed})
    ->Args({kMetis, kMixed})
    ->Args({kMetis, kSimp})
    ->Args({kNesdis, kMixed})
    ->Args({kDefault, kSuper});
BENCHMARK(BM_CachedSolve)
    ->Unit(benchmark::kMillisecond)
    ->Args({kAmd, kSimp, kSlih})
    ->Args({kAmd, kMixed, kSlih})
    ->Args({kMetis, kMixed, kSlih})
    ->Args({kMetis, kSimp, kSlih})
    ->Args({kNesdis, kMixed, kSlih})
    ->Args({kDefault, kSuper, kSlih})
    ->Args({kAmd, kSuper, static_cast<int>(Integrator::kTfli)})
    ->Args({kAmd, kSuper, static_cast<int>(Integrator::kSli)});

}  // namespace
}  // namespace pmd

PMD_BENCHMARK_MAIN()
