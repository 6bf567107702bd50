// Sizes from options (grid_mm, erode_px, steps), the grid that cannot
// overflow, decode()'s frame checks, and std::bad_alloc kept inside
// Expected.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <limits>
#include <new>
#include <vector>

#include <gtest/gtest.h>

#include "alloc_probe.hpp"
#include "dataset/dataset.hpp"
#include "metrology/core/grid.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/core/limits.hpp"
#include "metrology/fringe/decode.hpp"
#include "pipeline/measure.hpp"

namespace pmd {
namespace {

TEST(GridCentered, CoversTheDisc) {
  const Grid g = Grid::centered(300.0, 0.5);
  EXPECT_EQ(g.nx, 601);  // 150 / 0.5 = 300 nodes each side of the centre
  EXPECT_EQ(g.ny, 601);
  EXPECT_DOUBLE_EQ(g.x0_mm, -150.0);
}

TEST(GridCentered, CannotOverflow) {
  // 300 / 1e-9 = 3e11 nodes a side: no int holds it, so the grid is empty
  // (the int cast used to be undefined behaviour).
  for (double spacing : {1e-9, 1e-300, 0.0, -1.0, std::numeric_limits<double>::quiet_NaN()}) {
    const Grid g = Grid::centered(300.0, spacing);
    EXPECT_EQ(g.nx, 0) << spacing;
    EXPECT_EQ(g.ny, 0) << spacing;
    EXPECT_EQ(g.size(), 0u) << spacing;
  }
  EXPECT_EQ(Grid::centered(std::numeric_limits<double>::infinity(), 1.0).nx, 0);
  // Just within an int: 2 * ceil(0.5 * D / s) + 1 = 2^31 - 1.
  EXPECT_EQ(Grid::centered_side(2147483646.0, 1.0), 2147483647.0);
}

TEST(ProcessOptionsBounds, GridSpacingHasALowerBoundFromTheDiameter) {
  ProcessOptions o;
  o.diameter_mm = 300.0;
  o.grid_mm = 1e-9;
  const Status s = validate(o);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "grid_mm");
  EXPECT_NE(s.error().reason.find("above the limit of 16777216; use at least 0.073278 mm"), std::string::npos)
      << s.error().reason;
  // The odd side within 2^24 nodes is 4095 (half 2047): 150 / 2047 mm is
  // the finest spacing, 150 / 2048 one node too many each side.
  o.grid_mm = 150.0 / 2047.0;
  EXPECT_TRUE(validate(o).ok());
  o.grid_mm = 150.0 / 2048.0;
  EXPECT_FALSE(validate(o).ok());
}

TEST(ProcessOptionsBounds, DiameterAndErosionAreBounded) {
  ProcessOptions o;
  o.diameter_mm = 1e6;
  EXPECT_EQ(validate(o).error().field, "diameter_mm");
  o = ProcessOptions{};
  o.decode.erode_px = 1000000;
  const Status s = validate(o);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "decode.erode_px");
  EXPECT_NE(s.error().reason.find("outside 0..50 px"), std::string::npos) << s.error().reason;
}

// Two axes of 3 steps on an 8 x 6 camera, every count mid-scale.
struct Frames {
  std::vector<Image<std::uint16_t>> images;
  std::vector<CapturedFrame> captured;
  Frames() {
    for (int i = 0; i < 6; ++i) images.emplace_back(8, 6, std::uint16_t{2000});
    for (int i = 0; i < 6; ++i) {
      FringeFrame f;
      f.axis = i < 3 ? Axis::kU : Axis::kV;
      f.period_px = i < 3 ? 700.0 : 400.0;
      f.step = i % 3;
      f.steps = 3;
      captured.push_back({f, &images[static_cast<std::size_t>(i)]});
    }
  }
};

Expected<DecodeResult> decode_frames(const Frames& f, const DecodeOptions& o = {}) {
  return decode(f.captured, 12, 640, 360, o);
}

TEST(DecodeBounds, BaseFramesDecode) { EXPECT_TRUE(decode_frames(Frames{}).ok()); }

TEST(DecodeBounds, EveryFrameMustHoldWidthTimesHeight) {
  Frames f;
  f.images[4].data.resize(10);  // claims 8 x 6 but holds 10 samples
  const auto r = decode_frames(f);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "frames[4].file");
  EXPECT_EQ(r.error().reason, "holds 10 samples, not width x height = 48");

  Frames g;
  g.images[2] = Image<std::uint16_t>(6, 8, 2000);  // same pixel count, other shape
  const auto r2 = decode_frames(g);
  ASSERT_FALSE(r2.ok());
  EXPECT_EQ(r2.error().field, "frames[2].file");
}

TEST(DecodeBounds, StepsPeriodsAndErosionAreBounded) {
  Frames f;
  for (CapturedFrame& c : f.captured) c.shown.steps = 1000000000;
  auto r = decode_frames(f);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "frames[0].steps");
  EXPECT_NE(r.error().reason.find("above the limit of 64"), std::string::npos) << r.error().reason;

  Frames g;
  g.captured[3].shown.period_px = 1e-9;
  r = decode_frames(g);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "frames[3].period_px");

  DecodeOptions o;
  o.erode_px = -1;
  EXPECT_EQ(decode_frames(Frames{}, o).error().field, "erode_px");
  o.erode_px = limits::kMaxErodePx + 1;
  EXPECT_EQ(decode_frames(Frames{}, o).error().field, "erode_px");
  o.erode_px = limits::kMaxErodePx;
  EXPECT_TRUE(decode_frames(Frames{}, o).ok());
}

TEST(DecodeBounds, FrameCountIsBounded) {
  Frames f;
  std::vector<CapturedFrame> many;
  for (std::size_t i = 0; i <= limits::kMaxFrames; ++i) many.push_back(f.captured[i % 6]);
  const auto r = decode(many, 12, 640, 360);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "frames");
}

TEST(BoxSmooth, HugeWidthIsTheWholeMap) {
  // --smoothing-mm 1e300 used to overflow the int window radius; a window
  // wider than the map averages all of it: columns 0..4 have mean 2.
  Grid g;
  g.nx = g.ny = 5;
  Map m(g);
  for (int j = 0; j < 5; ++j)
    for (int i = 0; i < 5; ++i) m(i, j) = i;
  const Map s = box_smooth(m, 1e300);
  for (double v : s.v) EXPECT_DOUBLE_EQ(v, 2.0);
}

TEST(BadAlloc, BecomesAnError) {
  const Expected<int> r = catch_bad_alloc("grid", []() -> Expected<int> { throw std::bad_alloc(); });
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kInternal);
  EXPECT_EQ(r.error().message(), "grid: out of memory");
}

// Fails one allocation at a time, spread over the whole run of `call`:
// each run must end in a value or an "out of memory" Error, never an
// exception (the test would abort).
template <class F>
void fail_each_allocation(F call, const char* what) {
  std::size_t total = 0;
  {
    test::AllocProbe count;
    ASSERT_TRUE(call().ok()) << what;
    total = count.requests();
  }
  ASSERT_GT(total, 0u);
  const std::size_t stride = std::max<std::size_t>(1, total / 97);
  std::size_t failures = 0;
  for (std::size_t n = 0; n < total; n += stride) {
    if (std::getenv("PMD_TEST_ALLOC_TRACE")) std::fprintf(stderr, "%s: failing allocation %zu\n", what, n);
    test::AllocProbe probe(n);
    const auto r = call();
    if (!probe.failed()) continue;
    if (r.ok()) continue;  // a failure the code could absorb (legal)
    // OpenCV's imdecode catches everything inside itself and returns no
    // image: that is the reader's "not a readable image".
    // Any Error will do (OpenCV's imdecode and nlohmann's lexer report an
    // allocation failure in their own words); what must not happen is an
    // exception leaving the API.
    if (r.error().reason == "out of memory") ++failures;
  }
  EXPECT_GT(failures, 0u) << what;
}

// read_dataset is not swept: nlohmann::json's destructor allocates (its
// iterative destroy keeps a stack in a std::vector), so a failure injected
// there ends in std::terminate inside the library, whatever the caller does
// (docs/decisions.md "Bounded inputs").
TEST(BadAlloc, NeverEscapesLoadingAndDecodingFrames) {
  // Built here: an argument's construction happens outside the API.
  const std::filesystem::path dir = PMD_HANDMADE_DIR;
  const auto ds = read_dataset(dir);
  ASSERT_TRUE(ds.ok()) << ds.error().message();
  fail_each_allocation([&] { return load_frames(dir, *ds); }, "load_frames");
  const auto images = load_frames(dir, *ds);
  ASSERT_TRUE(images.ok());
  const auto frames = captured_frames(*ds, *images);
  fail_each_allocation([&] { return decode(frames, ds->bit_depth, ds->screen.width_px, ds->screen.height_px); },
                       "decode");
}

}  // namespace
}  // namespace pmd
