// The trace cache (sim/trace_cache.hpp): a cached trace renders exactly the
// frames a fresh trace renders, whatever the seed; an entry that is not
// whole, or is another scene's, is never used; the cache keeps to its size.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>

#include "sim/render.hpp"
#include "sim/trace_cache.hpp"
#include "sim_test_util.hpp"

namespace pmd::sim {
namespace {
namespace fs = std::filesystem;
using testing::small_scene;
using testing::two_period_sequence;

Scene rear_scene(std::uint64_t seed) {
  Scene s = small_scene(300, 8);
  s.sequence = two_period_sequence(64, 4);
  s.rear = RearReflection{};
  s.render.read_noise_fs = 0.01;
  s.render.seed = seed;
  return s;
}

// Runs the test body with PMD_SIM_TRACE_CACHE set to a fresh directory (or
// unset), restoring what the suite's preset set.
class TraceCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (const char* v = std::getenv("PMD_SIM_TRACE_CACHE")) saved_ = v;
    dir_ = fs::temp_directory_path() / ("pmd-trace-cache-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    use_cache(true);
  }
  void TearDown() override {
    if (saved_) ::setenv("PMD_SIM_TRACE_CACHE", saved_->c_str(), 1);
    else ::unsetenv("PMD_SIM_TRACE_CACHE");
    fs::remove_all(dir_);
  }
  void use_cache(bool on) {
    if (on) ::setenv("PMD_SIM_TRACE_CACHE", dir_.c_str(), 1);
    else ::unsetenv("PMD_SIM_TRACE_CACHE");
  }
  std::size_t entries() const {
    std::size_t n = 0;
    if (fs::exists(dir_))
      for (const auto& e : fs::directory_iterator(dir_)) n += e.path().extension() == ".trace";
    return n;
  }
  fs::path only_entry() const {
    for (const auto& e : fs::directory_iterator(dir_))
      if (e.path().extension() == ".trace") return e.path();
    return {};
  }
  static RenderedSequence must_render(const Scene& s) {
    auto r = render(s, 2);
    EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message());
    return r.ok() ? std::move(*r) : RenderedSequence{};
  }

  fs::path dir_;
  std::optional<std::string> saved_;
};

TEST_F(TraceCacheTest, ACachedTraceRendersTheFramesOfAFreshOneForAnySeed) {
  (void)must_render(rear_scene(1));  // traces, stores
  ASSERT_EQ(entries(), 1u);
  const RenderedSequence cached = must_render(rear_scene(2));  // another seed: the same entry
  EXPECT_EQ(entries(), 1u);
  use_cache(false);
  const RenderedSequence fresh = must_render(rear_scene(2));
  ASSERT_EQ(cached.images.size(), fresh.images.size());
  for (std::size_t k = 0; k < fresh.images.size(); ++k) EXPECT_EQ(cached.images[k].data, fresh.images[k].data) << "frame " << k;
  // And the seed still draws its own noise.
  EXPECT_NE(cached.images[0].data, must_render(rear_scene(1)).images[0].data);
}

TEST_F(TraceCacheTest, TheKeyIsTheSceneWithoutItsSeedAndTheProgram) {
  const std::string a = trace_key(rear_scene(1));
  ASSERT_FALSE(a.empty()) << "this test program has no GNU build id: the cache is off";
  EXPECT_EQ(a, trace_key(rear_scene(99)));
  Scene moved = rear_scene(1);
  moved.rear->thickness_mm += 0.001;
  EXPECT_NE(a, trace_key(moved));
  Scene noisier = rear_scene(1);
  noisier.render.read_noise_fs = 0.02;
  EXPECT_NE(a, trace_key(noisier));
  EXPECT_EQ(a.substr(0, a.find('\n')).size(), 40u) << "a SHA-1 build id in hex: " << a.substr(0, a.find('\n'));
}

TEST_F(TraceCacheTest, AnEntryThatIsNotWholeOrIsAnotherScenesIsTracedAgain) {
  const Scene s = rear_scene(1);
  (void)must_render(s);
  const fs::path entry = only_entry();
  const auto whole = fs::file_size(entry);
  const std::size_t pixels = static_cast<std::size_t>(s.camera.width) * static_cast<std::size_t>(s.camera.height);
  const TraceCache cache{dir_, 0};
  ASSERT_TRUE(load_trace(cache, trace_key(s), pixels).has_value());
  EXPECT_FALSE(load_trace(cache, trace_key(s), pixels + 1).has_value()) << "a camera of another size";
  Scene other = s;
  other.reflectance = 0.9;
  EXPECT_FALSE(load_trace(cache, trace_key(other), pixels).has_value()) << "another key";

  // Truncated: a miss, and the render traces again and stores a whole entry.
  fs::resize_file(entry, whole / 2);
  EXPECT_FALSE(load_trace(cache, trace_key(s), pixels).has_value());
  use_cache(false);
  const RenderedSequence fresh = must_render(s);
  use_cache(true);
  const RenderedSequence again = must_render(s);
  EXPECT_EQ(fs::file_size(entry), whole);
  EXPECT_EQ(again.images.back().data, fresh.images.back().data);

  // The same name holding another scene's tables (a hash collision): a miss.
  TraceTables t = *load_trace(cache, trace_key(s), pixels);
  std::string key = trace_key(s);
  key.back() = key.back() == '}' ? ']' : '}';
  store_trace(cache, key, t);
  fs::remove(entry);
  for (const auto& e : fs::directory_iterator(dir_)) fs::rename(e.path(), entry);
  EXPECT_FALSE(load_trace(cache, trace_key(s), pixels).has_value());

  // Garbage of the right length: a miss.
  { std::ofstream(entry, std::ios::binary | std::ios::trunc) << std::string(whole, 'x'); }
  EXPECT_FALSE(load_trace(cache, trace_key(s), pixels).has_value());
}

TEST_F(TraceCacheTest, KeepsToItsSizeDroppingTheLeastRecentlyUsed) {
  const Scene a = rear_scene(1);
  Scene b = rear_scene(1);
  b.reflectance = 0.9;
  (void)must_render(a);
  const std::uint64_t one = fs::file_size(only_entry());
  // Room for one entry and a half: storing b drops a.
  const TraceCache cache{dir_, one + one / 2};
  const std::size_t pixels = static_cast<std::size_t>(a.camera.width) * static_cast<std::size_t>(a.camera.height);
  TraceTables tb = *load_trace(cache, trace_key(a), pixels);
  store_trace(cache, trace_key(b), tb);
  EXPECT_EQ(entries(), 1u);
  EXPECT_FALSE(load_trace(cache, trace_key(a), pixels).has_value());
  EXPECT_TRUE(load_trace(cache, trace_key(b), pixels).has_value());
}

}  // namespace
}  // namespace pmd::sim
