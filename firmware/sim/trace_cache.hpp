// The traced scene's tables (what Renderer::create computes once per
// scene, seconds at 1920x1200) kept on disk between processes, for the test
// suite: many tests render the same wafer on the same rig, each in a
// process of its own, and a repeat study renders one wafer twenty times
// with only the noise seed changed.
//
// Off unless PMD_SIM_TRACE_CACHE names a directory (the test preset sets it
// to the build tree's sim-trace-cache/; pmdd and pmd-lab in use never set it).
// An entry is keyed by the scene's content without its noise seed (the
// trace does not use it) and by the build id of the program that traced
// it, so a rebuilt renderer never reads a table an older one wrote. Loads
// are checked whole (magic, the full key, every size); anything else is a
// miss and the scene is traced again. docs/simulator.md "The trace cache".
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "sim/scene.hpp"

namespace pmd::sim {

// Per lit camera pixel: its index, the panel cell (i, frac) per axis and
// the weight; the same for the rear reflection when there is one. base:
// per camera pixel, the signal with no panel light.
struct TraceTables {
  bool has_rear = false;
  std::vector<std::uint32_t> idx;
  std::vector<std::int32_t> iu, iv, iu2, iv2;
  std::vector<float> fu, fv, fu2, fv2, w1, w2;
  std::vector<float> base;
};

struct TraceCache {
  std::filesystem::path dir;
  std::uint64_t max_bytes = 0;  // beyond it the least recently used entries go; 0: no limit
};

// The cache PMD_SIM_TRACE_CACHE names (PMD_SIM_TRACE_CACHE_MB its size, 4096
// by default), or none.
std::optional<TraceCache> trace_cache_from_env();

// What the tables of `scene` depend on: the scene without render.seed, and
// the running program's build id. Empty when the program has no build id
// (then nothing is cached).
std::string trace_key(const Scene& scene);

// The tables stored under `key` for a camera of `pixels` pixels, or none
// (absent, another key behind the same hash, truncated, or unreadable).
std::optional<TraceTables> load_trace(const TraceCache& cache, const std::string& key, std::size_t pixels);
// Stores them under `key` (a temporary file renamed into place, so a reader
// sees a whole entry or none), then trims the cache to its size. Best
// effort: a cache that cannot be written costs only the next trace.
void store_trace(const TraceCache& cache, const std::string& key, const TraceTables& tables);

}  // namespace pmd::sim
