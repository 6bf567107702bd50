// integrate(): anchoring, exactness on wafer-shaped masks, islands, the
// factorization cache and input validation.
#include "metrology/integration/integrate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "surfaces.hpp"

namespace pmd {
namespace {

constexpr Integrator kAll[] = {Integrator::kTfli, Integrator::kHfli, Integrator::kSli, Integrator::kSlih};

// 100 mm "wafer" at 0.5 mm: disc, 3 mm notch at -y, three 2 mm holes.
test::Sampled wafer(const std::function<double(double, double)>& z, const std::function<double(double, double)>& zx,
                    const std::function<double(double, double)>& zy, const Grid& g = Grid::centered(100.0, 0.5)) {
  test::Sampled s = test::sample(g, z, zx, zy);
  test::apply_wafer_mask(s, 50.0, 3.0, {{20.0, 5.0, 2.0}, {-15.0, -25.0, 2.0}, {-3.0, 30.0, 1.2}});
  return s;
}

test::Sampled plane() {
  return wafer([](double x, double y) { return 0.8e-3 * x - 1.7e-3 * y + 0.25; },
               [](double, double) { return 0.8e-3; }, [](double, double) { return -1.7e-3; });
}

// Bowed wafer, radius of curvature 5 m, plus a saddle and a tilt.
test::Sampled paraboloid(const Grid& g = Grid::centered(100.0, 0.5)) {
  return wafer([](double x, double y) { return (x * x + y * y) / 1e4 + 2e-5 * (x * x - y * y) + 1e-4 * x - 0.01; },
               [](double x, double) { return 2 * x / 1e4 + 4e-5 * x + 1e-4; },
               [](double, double y) { return 2 * y / 1e4 - 4e-5 * y; }, g);
}

test::Sampled chirp_like() {
  // Something with curvature everywhere so different masks give different
  // heights: bow plus a mid-frequency ripple on the notched disc.
  return wafer([](double x, double y) { return (x * x + y * y) / 1e4 + 1e-3 * std::sin(0.3 * x) * std::cos(0.2 * y); },
               [](double x, double y) { return 2 * x / 1e4 + 3e-4 * std::cos(0.3 * x) * std::cos(0.2 * y); },
               [](double x, double y) { return 2 * y / 1e4 - 2e-4 * std::sin(0.3 * x) * std::sin(0.2 * y); });
}

// Max |z - truth| over the returned nodes, relative to the height range.
double max_rel_error(const Map& z, const Map& truth) {
  double worst = 0.0, lo = INFINITY, hi = -INFINITY;
  for (std::size_t p = 0; p < z.v.size(); ++p) {
    if (!std::isfinite(z.v[p])) continue;
    worst = std::max(worst, std::abs(z.v[p] - truth.v[p]));
    lo = std::min(lo, truth.v[p]);
    hi = std::max(hi, truth.v[p]);
  }
  return worst / std::max(hi - lo, std::abs(hi));
}

IntegrationOptions seeded(const test::Sampled& s, Integrator m, double x = 0.0, double y = 0.0) {
  IntegrationOptions o;
  o.method = m;
  o.seed_x_mm = x;
  o.seed_y_mm = y;
  const int i = static_cast<int>(std::lround((x - s.z.grid.x0_mm) / s.z.grid.dx_mm));
  const int j = static_cast<int>(std::lround((y - s.z.grid.y0_mm) / s.z.grid.dy_mm));
  o.seed_z = s.z(i, j);
  return o;
}

// --- anchoring and exactness ------------------------------------------------

TEST(IntegrationAnchor, SeedHeightReproducedExactly) {
  const test::Sampled s = paraboloid();
  for (Integrator m : kAll) {
    IntegrationOptions o;
    o.method = m;
    o.seed_x_mm = 12.3;  // nearest node (12.5, -7.0)
    o.seed_y_mm = -7.1;
    o.seed_z = 123.456789;
    IntegrationReport rep;
    auto z = integrate(s.sx, s.sy, o, nullptr, &rep);
    ASSERT_TRUE(z.ok()) << z.error().message();
    EXPECT_EQ(rep.seed_i, 125);
    EXPECT_EQ(rep.seed_j, 86);
    EXPECT_EQ((*z)(125, 86), 123.456789) << to_string(m);
  }
}

TEST(IntegrationAnchor, SeedOnAMissingSampleSnapsToNearestValid) {
  const test::Sampled s = paraboloid();
  // (20, 5) is the centre of a 2 mm hole; snap radius 2 nodes does not reach.
  IntegrationOptions o;
  o.seed_x_mm = 20.0;
  o.seed_y_mm = 5.0;
  o.seed_fallback = false;
  auto z = integrate(s.sx, s.sy, o);
  ASSERT_FALSE(z.ok());
  EXPECT_EQ(z.error().field, "seed");
  // (20, 6.6) is just inside the hole edge: snaps to the valid node (20, 7).
  o.seed_y_mm = 6.6;
  o.seed_z = 1.0;
  IntegrationReport rep;
  z = integrate(s.sx, s.sy, o, nullptr, &rep);
  ASSERT_TRUE(z.ok()) << z.error().message();
  EXPECT_EQ(rep.seed_i, 140);
  EXPECT_EQ(rep.seed_j, 114);
  EXPECT_EQ((*z)(140, 114), 1.0);
  EXPECT_FALSE(rep.seed_moved);
}

TEST(IntegrationAnchor, SeedWithoutDataMovesToTheNearestNodeOfTheLargestIsland) {
  // The centre of the hole of radius 2 mm at (20, 5) with the default
  // fallback: the seed moves to the nearest valid node, on the hole's rim
  // 2 mm away (e.g. (20, 7)), keeps the seed height and the report says so.
  const test::Sampled s = paraboloid();
  IntegrationOptions o;
  o.seed_x_mm = 20.0;
  o.seed_y_mm = 5.0;
  o.seed_z = 1.0;
  IntegrationReport rep;
  auto z = integrate(s.sx, s.sy, o, nullptr, &rep);
  ASSERT_TRUE(z.ok()) << z.error().message();
  EXPECT_TRUE(rep.seed_moved);
  const Grid& g = z->grid;
  const double d = std::hypot(g.x(rep.seed_i) - 20.0, g.y(rep.seed_j) - 5.0);
  EXPECT_NEAR(d, 2.0, 1e-9);
  EXPECT_EQ((*z)(rep.seed_i, rep.seed_j), 1.0);
  // The largest island: every node of the disc but the holes' has height.
  EXPECT_EQ(rep.islands, 1);
  // A seed off the data altogether ((49, 49): the grid's corner, outside
  // the disc) moves too.
  o.seed_x_mm = o.seed_y_mm = 49.0;
  z = integrate(s.sx, s.sy, o, nullptr, &rep);
  ASSERT_TRUE(z.ok()) << z.error().message();
  EXPECT_TRUE(rep.seed_moved);
}

TEST(IntegrationAnchor, PlaneExactWithEveryMethodOnNotchedDiscWithHoles) {
  const test::Sampled s = plane();
  for (Integrator m : kAll) {
    IntegrationReport rep;
    auto z = integrate(s.sx, s.sy, seeded(s, m), nullptr, &rep);
    ASSERT_TRUE(z.ok()) << z.error().message();
    EXPECT_EQ(rep.islands, 1);
    EXPECT_EQ(rep.samples_used, test::count_finite(s.z));
    EXPECT_EQ(test::count_finite(*z), rep.samples_used);
    EXPECT_LT(max_rel_error(*z, s.z), 1e-9) << to_string(m);
    EXPECT_LT(rep.residual_rms, 1e-12) << to_string(m);
  }
}

TEST(IntegrationAnchor, ParaboloidExactWithEveryMethodOnNotchedDiscWithHoles) {
  const test::Sampled s = paraboloid();
  for (Integrator m : kAll) {
    auto z = integrate(s.sx, s.sy, seeded(s, m, -10.0, 20.0));
    ASSERT_TRUE(z.ok()) << z.error().message();
    EXPECT_LT(max_rel_error(*z, s.z), 1e-9) << to_string(m);
  }
}

TEST(IntegrationAnchor, AnisotropicSpacingKeepsHeightUnits) {
  // dx = 0.5 mm, dy = 0.8 mm: heights in mm, still exact.
  const Grid g{-50.0, -50.0, 0.5, 0.8, 201, 126};
  const test::Sampled s = paraboloid(g);
  for (Integrator m : kAll) {
    auto z = integrate(s.sx, s.sy, seeded(s, m, 0.0, 0.4));
    ASSERT_TRUE(z.ok()) << z.error().message();
    EXPECT_LT(max_rel_error(*z, s.z), 1e-9) << to_string(m);
  }
}

TEST(IntegrationAnchor, SolverConfigurationsAgree) {
  const test::Sampled s = chirp_like();
  auto ref = integrate(s.sx, s.sy, seeded(s, Integrator::kSlih));
  ASSERT_TRUE(ref.ok());
  using O = FactorConfig::Ordering;
  using K = FactorConfig::Kind;
  for (O o : {O::kCholmodDefault, O::kAmd, O::kMetis, O::kNesdis})
    for (K k : {K::kSimplicial, K::kSupernodal, K::kSupernodalThenSimplicial}) {
      IntegrationCache cache(1, FactorConfig{o, k});
      auto z = integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &cache);
      ASSERT_TRUE(z.ok()) << z.error().message();
      double worst = 0.0;
      for (std::size_t p = 0; p < z->v.size(); ++p)
        if (std::isfinite(ref->v[p])) worst = std::max(worst, std::abs(z->v[p] - ref->v[p]));
      EXPECT_LT(worst, 1e-10) << static_cast<int>(o) << "/" << static_cast<int>(k);
    }
}

// --- islands ------------------------------------------------------------------

// The plane wafer cut in two by a 1 mm wide band at x in (-0.6, 0.6), plus a
// single isolated sample.
test::Sampled split_plane(std::size_t* left, std::size_t* right) {
  test::Sampled s = plane();
  const Grid& g = s.z.grid;
  *left = *right = 0;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      if (std::abs(g.x(i)) < 0.6) test::drop(s, i, j);
      if (!s.z.valid(i, j)) continue;
      (g.x(i) < 0 ? *left : *right) += 1;
    }
  return s;
}

TEST(IntegrationIslands, OnlyTheSeedIslandIsReturnedOthersCounted) {
  std::size_t left = 0, right = 0;
  const test::Sampled s = split_plane(&left, &right);
  for (Integrator m : kAll) {
    IntegrationReport rep;
    auto z = integrate(s.sx, s.sy, seeded(s, m, -20.0, 0.0), nullptr, &rep);
    ASSERT_TRUE(z.ok()) << z.error().message();
    EXPECT_EQ(rep.islands, 2);
    EXPECT_EQ(rep.samples_used, left);
    EXPECT_EQ(rep.samples_dropped, right);
    EXPECT_EQ(test::count_finite(*z), left);
    for (int j = 0; j < z->grid.ny; ++j)
      for (int i = 0; i < z->grid.nx; ++i)
        if (z->grid.x(i) > 0) {
          ASSERT_FALSE(z->valid(i, j));
        }
    EXPECT_LT(max_rel_error(*z, s.z), 1e-9) << to_string(m);
  }
  // Seed on the other side: the other island comes back.
  IntegrationReport rep;
  auto z = integrate(s.sx, s.sy, seeded(s, Integrator::kSlih, 20.0, 0.0), nullptr, &rep);
  ASSERT_TRUE(z.ok());
  EXPECT_EQ(rep.samples_used, right);
  EXPECT_EQ(rep.samples_dropped, left);
  EXPECT_LT(max_rel_error(*z, s.z), 1e-9);
}

// A reflective die cut off by a street of missing nodes (dark dies around
// it): kBridge gives it the piston of the seed island's surface around it.
// On a quadratic wafer the local quadratic is exact, so the bridged heights
// are the truth; the die's shape is its own slopes' either way.
test::Sampled framed_die(std::size_t* die_nodes) {
  test::Sampled s = paraboloid();
  const Grid& g = s.z.grid;
  *die_nodes = 0;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      const bool in_frame = x > 18.4 && x < 31.6 && y > -6.6 && y < 6.6;
      const bool in_die = x >= 20 && x <= 30 && y >= -5 && y <= 5;
      if (in_frame && !in_die) test::drop(s, i, j);
      if (in_die && s.z.valid(i, j)) ++*die_nodes;
    }
  return s;
}

TEST(IntegrationIslands, BridgePolicyGivesACutOffDieTheSurroundingSurface) {
  std::size_t die = 0;
  const test::Sampled s = framed_die(&die);
  ASSERT_GT(die, 300u);
  for (Integrator m : kAll) {
    IntegrationOptions o = seeded(s, m);
    o.islands = IslandPolicy::kBridge;
    IntegrationReport rep;
    auto z = integrate(s.sx, s.sy, o, nullptr, &rep);
    ASSERT_TRUE(z.ok()) << z.error().message();
    EXPECT_EQ(rep.islands, 2);
    EXPECT_EQ(rep.islands_bridged, 1);
    EXPECT_EQ(rep.samples_bridged, die);
    EXPECT_EQ(rep.samples_dropped, 0u);
    EXPECT_EQ(test::count_finite(*z), test::count_finite(s.sx));
    EXPECT_LT(max_rel_error(*z, s.z), 1e-9) << to_string(m);
    // The same data under the seed policy: the die is dropped.
    o.islands = IslandPolicy::kSeedIsland;
    auto d = integrate(s.sx, s.sy, o, nullptr, &rep);
    ASSERT_TRUE(d.ok());
    EXPECT_EQ(rep.samples_dropped, die);
    EXPECT_EQ(rep.islands_bridged, 0);
  }
}

TEST(IntegrationIslands, BridgePolicyLeavesAnIslandWithNoSurfaceAroundIt) {
  // A 5 x 5 patch 50 mm from the 5 x 5 seed island: beyond the bridge's
  // longest reach (40 mm), so no surface is known around it; dropped.
  const Grid g{0, 0, 1, 1, 60, 60};
  Map sx(g), sy(g);
  for (int j = 0; j < 60; ++j)
    for (int i = 0; i < 60; ++i)
      if ((i < 5 && j < 5) || (i >= 55 && j >= 55)) sx(i, j) = sy(i, j) = 0.01;
  IntegrationOptions o;
  o.seed_x_mm = 1;
  o.seed_y_mm = 1;
  o.islands = IslandPolicy::kBridge;
  IntegrationReport rep;
  auto z = integrate(sx, sy, o, nullptr, &rep);
  ASSERT_TRUE(z.ok()) << z.error().message();
  EXPECT_EQ(rep.islands, 2);
  EXPECT_EQ(rep.islands_bridged, 0);
  EXPECT_EQ(rep.samples_dropped, 25u);
  EXPECT_FALSE(z->valid(57, 57));
  EXPECT_EQ(parse_island_policy("bridge").value(), IslandPolicy::kBridge);
  EXPECT_STREQ(to_string(IslandPolicy::kBridge), "bridge");
}

TEST(IntegrationIslands, RejectPolicyFailsWithTheIslandSizes) {
  std::size_t left = 0, right = 0;
  const test::Sampled s = split_plane(&left, &right);
  IntegrationOptions o = seeded(s, Integrator::kSlih, -20.0, 0.0);
  o.islands = IslandPolicy::kReject;
  auto z = integrate(s.sx, s.sy, o);
  ASSERT_FALSE(z.ok());
  EXPECT_EQ(z.error().field, "mask");
  EXPECT_EQ(z.error().code, ErrorCode::kDegenerate);
  EXPECT_NE(z.error().reason.find("2 disconnected islands"), std::string::npos) << z.error().reason;
  EXPECT_NE(z.error().reason.find(std::to_string(left)), std::string::npos) << z.error().reason;
  // A single island passes under the same policy.
  const test::Sampled one = plane();
  o = seeded(one, Integrator::kSlih);
  o.islands = IslandPolicy::kReject;
  EXPECT_TRUE(integrate(one.sx, one.sy, o).ok());
}

TEST(IntegrationIslands, DiagonalContactDoesNotConnect) {
  // Two 3x3 blocks touching only at a corner are two islands (4-connectivity).
  const Grid g{0, 0, 1, 1, 6, 6};
  Map sx(g), sy(g);
  for (int j = 0; j < 6; ++j)
    for (int i = 0; i < 6; ++i)
      if ((i < 3 && j < 3) || (i >= 3 && j >= 3)) sx(i, j) = sy(i, j) = 0.1;
  IntegrationOptions o;
  o.seed_x_mm = 1;
  o.seed_y_mm = 1;
  IntegrationReport rep;
  auto z = integrate(sx, sy, o, nullptr, &rep);
  ASSERT_TRUE(z.ok()) << z.error().message();
  EXPECT_EQ(rep.islands, 2);
  EXPECT_EQ(rep.samples_used, 9u);
  EXPECT_EQ(rep.samples_dropped, 9u);
  EXPECT_NEAR((*z)(2, 2), 0.2, 1e-12);  // (1,1) -> (2,2) on a plane of slope 0.1 in x and y
}

TEST(IntegrationIslands, SingleSampleIslandHoldsJustTheSeed) {
  const Grid g{0, 0, 1, 1, 5, 5};
  Map sx(g), sy(g);
  sx(2, 2) = sy(2, 2) = 0.3;
  sx(0, 0) = sy(0, 0) = sx(1, 0) = sy(1, 0) = 0.1;
  IntegrationOptions o;
  o.seed_x_mm = 2;
  o.seed_y_mm = 2;
  o.seed_z = -4.0;
  IntegrationReport rep;
  auto z = integrate(sx, sy, o, nullptr, &rep);
  ASSERT_TRUE(z.ok()) << z.error().message();
  EXPECT_EQ(rep.islands, 2);
  EXPECT_EQ(rep.samples_used, 1u);
  EXPECT_EQ((*z)(2, 2), -4.0);
  EXPECT_EQ(test::count_finite(*z), 1u);
}

// --- cache --------------------------------------------------------------------

TEST(IntegrationCacheTest, SecondSolveHitsAndIsIdentical) {
  const test::Sampled s = chirp_like();
  IntegrationCache cache;
  IntegrationReport r1, r2;
  auto z1 = integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &cache, &r1);
  auto z2 = integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &cache, &r2);
  ASSERT_TRUE(z1.ok() && z2.ok());
  EXPECT_FALSE(r1.cache_hit);
  EXPECT_TRUE(r2.cache_hit);
  EXPECT_GT(r1.factor_s, 0.0);
  EXPECT_EQ(r2.factor_s, 0.0);
  EXPECT_EQ(cache.size(), 1u);
  EXPECT_EQ(cache.hits(), 1u);
  EXPECT_EQ(cache.misses(), 1u);
  ASSERT_EQ(z1->v.size(), z2->v.size());
  for (std::size_t p = 0; p < z1->v.size(); ++p)
    ASSERT_TRUE(z1->v[p] == z2->v[p] || (std::isnan(z1->v[p]) && std::isnan(z2->v[p]))) << p;
  // New slope values on the same mask also hit (the factorization depends on
  // the mask and spacing only), and so does another method.
  test::Sampled s2 = s;
  for (double& v : s2.sx.v) v *= 2.0;
  IntegrationReport r3;
  auto z3 = integrate(s2.sx, s2.sy, seeded(s2, Integrator::kTfli), &cache, &r3);
  ASSERT_TRUE(z3.ok());
  EXPECT_TRUE(r3.cache_hit);
}

TEST(IntegrationCacheTest, DifferentMaskOrSpacingMisses) {
  const test::Sampled s = chirp_like();
  IntegrationCache cache(2);
  IntegrationReport rep;
  ASSERT_TRUE(integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_FALSE(rep.cache_hit);
  // One more missing sample.
  test::Sampled t = s;
  test::drop(t, 150, 40);
  ASSERT_TRUE(integrate(t.sx, t.sy, seeded(t, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_FALSE(rep.cache_hit);
  // Same mask, other spacing.
  test::Sampled u = s;
  u.sx.grid.dx_mm = u.sy.grid.dx_mm = 0.25;
  ASSERT_TRUE(integrate(u.sx, u.sy, seeded(s, Integrator::kSlih, 0.0, 0.0), &cache, &rep).ok());
  EXPECT_FALSE(rep.cache_hit);
  // Capacity 2: the least recently used (the first mask) was evicted.
  EXPECT_EQ(cache.size(), 2u);
  ASSERT_TRUE(integrate(t.sx, t.sy, seeded(t, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_TRUE(rep.cache_hit);
  ASSERT_TRUE(integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_FALSE(rep.cache_hit);
  EXPECT_EQ(cache.misses(), 4u);
  cache.clear();
  EXPECT_EQ(cache.size(), 0u);
}

// A bound on what is held while a new mask is factorized: a large factor
// goes before the next is made, a small one stays (pmdd lets a 300 mm
// factor go when the uncertainty's coarse grid is factorized, and keeps
// the coarse one).
TEST(IntegrationCacheTest, ABoundOnWhatIsHeldLetsLargeFactorsGoBeforeTheNextIsMade) {
  const test::Sampled large = paraboloid(Grid::centered(100.0, 0.5));  // about 31 000 unknowns
  const test::Sampled small = paraboloid(Grid::centered(20.0, 0.5));   // about 1 300
  test::Sampled other = large;
  test::drop(other, 100, 40);
  IntegrationCache cache(4, FactorConfig{}, std::size_t{1} << 20);
  IntegrationReport rep;
  ASSERT_TRUE(integrate(large.sx, large.sy, seeded(large, Integrator::kSlih), &cache, &rep).ok());
  ASSERT_TRUE(integrate(small.sx, small.sy, seeded(small, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_EQ(cache.size(), 1u) << "the large factor, over 1 MB, went before the small one was made";
  ASSERT_TRUE(integrate(other.sx, other.sy, seeded(other, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_EQ(cache.size(), 2u) << "the small factor, under 1 MB, stayed";
  ASSERT_TRUE(integrate(small.sx, small.sy, seeded(small, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_TRUE(rep.cache_hit);
  ASSERT_TRUE(integrate(large.sx, large.sy, seeded(large, Integrator::kSlih), &cache, &rep).ok());
  EXPECT_FALSE(rep.cache_hit);
  // Without the bound every factor is kept.
  IntegrationCache unbounded(4);
  for (const test::Sampled* s : {&large, &small, static_cast<const test::Sampled*>(&other)})
    ASSERT_TRUE(integrate(s->sx, s->sy, seeded(*s, Integrator::kSlih), &unbounded, &rep).ok());
  EXPECT_EQ(unbounded.size(), 3u);
}

TEST(IntegrationCacheTest, MovedCacheKeepsItsFactorizations) {
  const test::Sampled s = chirp_like();
  IntegrationCache a;
  ASSERT_TRUE(integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &a).ok());
  IntegrationCache b = std::move(a);
  IntegrationReport rep;
  ASSERT_TRUE(integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &b, &rep).ok());
  EXPECT_TRUE(rep.cache_hit);
  // The moved-from cache is empty but still usable (behaves like no cache).
  EXPECT_EQ(a.size(), 0u);  // NOLINT(bugprone-use-after-move)
  ASSERT_TRUE(integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), &a, &rep).ok());
  EXPECT_FALSE(rep.cache_hit);
}

// --- bad input ----------------------------------------------------------------

void expect_error(const Expected<Map>& z, const std::string& field) {
  ASSERT_FALSE(z.ok()) << "expected an error on " << field;
  EXPECT_EQ(z.error().field, field) << z.error().message();
  EXPECT_FALSE(z.error().reason.empty());
}

TEST(IntegrationBadInput, AllNaNSlopes) {
  const Grid g{0, 0, 1, 1, 8, 8};
  const Map nan(g), ok(g, 0.1);
  expect_error(integrate(nan, ok, {}), "slope_x");
  expect_error(integrate(ok, nan, {}), "slope_y");
  // Finite in both maps but never at the same node.
  Map a(g), b(g);
  for (std::size_t p = 0; p < g.size(); ++p) (p % 2 ? a : b).v[p] = 0.1;
  expect_error(integrate(a, b, {}), "slope_y");
}

TEST(IntegrationBadInput, NonPositiveSpacing) {
  test::Sampled s = plane();
  for (double bad : {0.0, -0.5, kNaN}) {
    test::Sampled t = s;
    t.sx.grid.dx_mm = t.sy.grid.dx_mm = bad;
    expect_error(integrate(t.sx, t.sy, {}), "dx");
    t = s;
    t.sx.grid.dy_mm = t.sy.grid.dy_mm = bad;
    expect_error(integrate(t.sx, t.sy, {}), "dy");
  }
}

TEST(IntegrationBadInput, MismatchedMaps) {
  const test::Sampled s = plane();
  Map small(Grid{-50, -50, 0.5, 0.5, 200, 201}, 0.0);
  expect_error(integrate(s.sx, small, {}), "slope_y");
  Map shifted = s.sy;
  shifted.grid.x0_mm += 0.25;
  expect_error(integrate(s.sx, shifted, {}), "slope_y");
  Map short_values = s.sx;
  short_values.v.pop_back();
  expect_error(integrate(short_values, s.sy, {}), "slope_x");
  expect_error(integrate(Map{}, Map{}, {}), "slope_x");
}

TEST(IntegrationBadInput, SeedOutsideTheData) {
  const test::Sampled s = plane();
  IntegrationOptions o;
  o.seed_x_mm = 80.0;  // off the grid
  expect_error(integrate(s.sx, s.sy, o), "seed");
  o.seed_x_mm = 49.0;  // on the grid, outside the disc corner region
  o.seed_y_mm = 49.0;
  o.seed_fallback = false;
  expect_error(integrate(s.sx, s.sy, o), "seed");
  o.seed_x_mm = kNaN;
  expect_error(integrate(s.sx, s.sy, o), "seed");
  o = {};
  o.seed_z = INFINITY;
  expect_error(integrate(s.sx, s.sy, o), "seed_z");
  o = {};
  o.seed_snap_nodes = -1;
  o.seed_x_mm = 20.0;  // in a hole, so snapping is needed
  o.seed_y_mm = 5.0;
  expect_error(integrate(s.sx, s.sy, o), "seed_snap_nodes");
}

TEST(IntegrationBadInput, MethodNames) {
  for (Integrator m : kAll) {
    auto back = parse_integrator(to_string(m));
    ASSERT_TRUE(back.ok());
    EXPECT_EQ(*back, m);
  }
  for (const char* bad : {"", "SLIH", "southwell", "slih "}) {
    auto m = parse_integrator(bad);
    ASSERT_FALSE(m.ok()) << bad;
    EXPECT_EQ(m.error().field, "method");
  }
  const test::Sampled s = plane();
  IntegrationOptions o;
  o.method = static_cast<Integrator>(17);
  expect_error(integrate(s.sx, s.sy, o), "method");
  EXPECT_EQ(parse_island_policy("reject").value(), IslandPolicy::kReject);
  EXPECT_EQ(parse_island_policy("bogus").error().field, "islands");
}

TEST(IntegrationBadInput, DifferentNaNMasksUseTheCommonPart) {
  // Only-one-finite samples are treated as missing: counted, left NaN.
  test::Sampled s = plane();
  s.sx(100, 90) = kNaN;
  s.sy(60, 120) = kNaN;
  IntegrationReport rep;
  auto z = integrate(s.sx, s.sy, seeded(s, Integrator::kSlih), nullptr, &rep);
  ASSERT_TRUE(z.ok()) << z.error().message();
  EXPECT_EQ(rep.samples_partial, 2u);
  EXPECT_FALSE(z->valid(100, 90));
  EXPECT_FALSE(z->valid(60, 120));
  EXPECT_EQ(rep.samples_used, test::count_finite(s.z) - 2);
  EXPECT_LT(max_rel_error(*z, s.z), 1e-9);
}

TEST(IntegrationBadInput, NeverANaNFilledSuccess) {
  // Random masks of decreasing density: either an error, or every sample of
  // the seed's island finite.
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (double keep : {0.9, 0.6, 0.4, 0.2, 0.05}) {
    const Grid g{-10, -10, 1, 1, 21, 21};
    Map sx(g), sy(g);
    for (std::size_t p = 0; p < g.size(); ++p)
      if (u(rng) < keep) sx.v[p] = sy.v[p] = 0.01 * (u(rng) - 0.5);
    for (Integrator m : kAll) {
      IntegrationOptions o;
      o.method = m;
      IntegrationReport rep;
      auto z = integrate(sx, sy, o, nullptr, &rep);
      if (!z.ok()) {
        EXPECT_EQ(z.error().field, "seed");
        continue;
      }
      EXPECT_EQ(test::count_finite(*z), rep.samples_used);
      EXPECT_GE(rep.samples_used, 1u);
      EXPECT_TRUE(std::isfinite(rep.residual_rms));
    }
  }
}

}  // namespace
}  // namespace pmd
