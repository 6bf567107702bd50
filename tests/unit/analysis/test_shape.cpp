#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <cstdio>
#include <limits>
#include <numbers>

#include "metrology/analysis/bow_warp.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/analysis/report.hpp"
#include "metrology/analysis/sphere.hpp"
#include "synth.hpp"

namespace pmd {
namespace {

using test::height_on_disc;
using test::sphere_height;

const Grid kShapeGrid = Grid::centered(200.0, 0.5);

TEST(FitSphere, RecoversRadiusOfAnExactSphere) {
  for (double R : {2000.0, 1.0e5, -500.0, -3.0e4}) {
    const Map z = height_on_disc(kShapeGrid, 200.0, [R](double x, double y) { return sphere_height(R, x, y); });
    auto f = fit_sphere(z);
    ASSERT_TRUE(f.ok()) << f.error().message();
    EXPECT_NEAR(f->radius_mm / R, 1.0, 1e-6) << "R = " << R;
    EXPECT_NEAR(f->curvature_per_mm * R, 1.0, 1e-6) << "R = " << R;
    EXPECT_LT(f->residual_rms_mm, 1e-9);
    EXPECT_NEAR(f->center_z_mm / R, 1.0, 1e-6);
    EXPECT_NEAR(f->center_x_mm, 0.0, 1e-6 * std::abs(R));
    std::printf("fit_sphere R = %g mm: relative error %.2e, residual rms %.2e mm\n", R, f->radius_mm / R - 1.0,
                f->residual_rms_mm);
  }
}

TEST(FitSphere, ShiftedTiltedSphereAndNotAParaboloid) {
  // Centre at (7, -4, 800 + 3): an exact sphere, far from a paraboloid at
  // r = 100 mm (the paraboloid differs by r^4/(8R^3) = 24 um).
  const double R = 800.0, cx = 7.0, cy = -4.0, cz = R + 3.0;
  const Map z = height_on_disc(kShapeGrid, 200.0, [&](double x, double y) {
    return cz - std::sqrt(R * R - (x - cx) * (x - cx) - (y - cy) * (y - cy));
  });
  auto f = fit_sphere(z);
  ASSERT_TRUE(f.ok());
  EXPECT_NEAR(f->radius_mm, R, 1e-6 * R);
  EXPECT_NEAR(f->center_x_mm, cx, 1e-6);
  EXPECT_NEAR(f->center_y_mm, cy, 1e-6);
  EXPECT_NEAR(f->center_z_mm, cz, 1e-6);
  EXPECT_LT(f->residual_pv_mm, 1e-9);
  // A paraboloid with the same vertex curvature does leave a residual.
  const Map p = height_on_disc(kShapeGrid, 200.0, [&](double x, double y) { return (x * x + y * y) / (2 * R); });
  auto fp = fit_sphere(p);
  ASSERT_TRUE(fp.ok());
  EXPECT_GT(fp->residual_pv_mm, 1e-3);
}

TEST(FitSphere, PlaneHasZeroCurvatureAndResidualsAreMeasured) {
  const Map plane = height_on_disc(kShapeGrid, 200.0, [](double x, double y) { return 0.2 + 1e-3 * x - 2e-3 * y; });
  auto f = fit_sphere(plane);
  ASSERT_TRUE(f.ok());
  EXPECT_NEAR(f->curvature_per_mm, 0.0, 1e-12);
  EXPECT_GT(std::abs(f->radius_mm), 1e9);
  EXPECT_LT(f->residual_rms_mm, 1e-9);
  // A 1 um cosine ripple over the sphere shows up as ~2 um PV, ~0.7 um RMS.
  const Map rip = height_on_disc(kShapeGrid, 200.0, [](double x, double y) {
    return sphere_height(5000.0, x, y) + 1e-3 * std::cos(2 * M_PI * x / 20.0) * std::cos(2 * M_PI * y / 20.0);
  });
  auto fr = fit_sphere(rip);
  ASSERT_TRUE(fr.ok());
  EXPECT_NEAR(fr->residual_pv_mm, 2e-3, 2e-4);
  EXPECT_NEAR(fr->residual_rms_mm, 0.5e-3, 5e-5);
  EXPECT_NEAR(fr->radius_mm, 5000.0, 5.0);
}

TEST(FitSphere, RejectsTooLittleData) {
  Map z(kShapeGrid);
  auto f = fit_sphere(z);
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.error().field, "height");
  EXPECT_EQ(f.error().code, ErrorCode::kDegenerate);
  for (int i = 0; i < kShapeGrid.nx; ++i) z(i, 100) = 0.0;  // one line
  f = fit_sphere(z);
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.error().code, ErrorCode::kDegenerate);
  EXPECT_FALSE(fit_sphere(Map{}).ok());
}

TEST(BowWarp, TiltedParaboloidBowIsTheSagittaAtTheThreePointRadius) {
  const double R = 5000.0;
  const auto surf = [R](double x, double y) { return (x * x + y * y) / (2 * R) + 1e-3 * x - 2e-3 * y + 0.1; };
  const Map z = height_on_disc(kShapeGrid, 200.0, surf);
  BowWarpOptions o;
  o.wafer_diameter_mm = 200.0;
  o.edge_exclusion_mm = 3.0;
  auto bw = bow_warp(z, o);
  ASSERT_TRUE(bw.ok()) << bw.error().message();
  const double ra = 97.0, sag = ra * ra / (2 * R);
  // Concave up: the centre is below the three-point plane, bow < 0.
  EXPECT_NEAR(bw->bow_mm, -sag, 2e-5);
  EXPECT_DOUBLE_EQ(bw->analysed_radius_mm, ra);
  // Best-fit plane: tilt removed, deviation spans centre (0) to rim (sag).
  EXPECT_NEAR(bw->warp_mm, sag, 1e-9);
  EXPECT_NEAR(bw->warp_plane.slope_x, 1e-3, 1e-12);
  EXPECT_NEAR(bw->warp_plane.slope_y, -2e-3, 1e-12);
  EXPECT_NEAR(bw->three_point_plane.slope_x, 1e-3, 1e-7);
  // Three points at 90, 210, 330 deg on r = 97 mm.
  EXPECT_NEAR(bw->reference_points[0].x_mm, 0.0, 1e-9);
  EXPECT_NEAR(bw->reference_points[0].y_mm, ra, 1e-9);
  EXPECT_NEAR(bw->reference_points[1].x_mm, -ra * std::sqrt(3.0) / 2, 1e-9);

  // Convex up: bow > 0.
  const Map zc = height_on_disc(kShapeGrid, 200.0, [&](double x, double y) { return -surf(x, y); });
  auto bwc = bow_warp(zc, o);
  ASSERT_TRUE(bwc.ok());
  EXPECT_NEAR(bwc->bow_mm, sag, 2e-5);

  // Three-point warp reference: for a paraboloid the same plane up to offset.
  o.warp_reference = WarpReference::kThreePoint;
  auto bw3 = bow_warp(z, o);
  ASSERT_TRUE(bw3.ok());
  EXPECT_NEAR(bw3->warp_mm, sag, 2e-5);
  EXPECT_NEAR(bw3->max_deviation_mm, 0.0, 2e-5);  // the rim lies on the three-point plane

  // Edge exclusion moves the reference circle.
  o.edge_exclusion_mm = 10.0;
  o.warp_reference = WarpReference::kBestFitPlane;
  auto bw10 = bow_warp(z, o);
  ASSERT_TRUE(bw10.ok());
  EXPECT_NEAR(bw10->bow_mm, -90.0 * 90.0 / (2 * R), 2e-5);
  EXPECT_NEAR(bw10->warp_mm, 90.0 * 90.0 / (2 * R), 1e-9);
  std::printf("bow %.6f mm (analytic %.6f), warp %.9f mm (analytic %.9f)\n", bw->bow_mm, -sag, bw->warp_mm, sag);
}

TEST(BowWarp, PureTiltHasNoBowAndNoWarp) {
  const Map z = height_on_disc(kShapeGrid, 200.0, [](double x, double y) { return 0.05 + 3e-3 * x + 1e-3 * y; });
  for (auto ref : {WarpReference::kBestFitPlane, WarpReference::kThreePoint}) {
    auto bw = bow_warp(z, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0, .warp_reference = ref});
    ASSERT_TRUE(bw.ok());
    EXPECT_NEAR(bw->warp_mm, 0.0, 1e-12);
    EXPECT_NEAR(bw->bow_mm, 0.0, 1e-12);
  }
}

TEST(BowWarp, SaddleWarpIsNotBow) {
  // z = (x^2 - y^2) / (2R): large warp, yet zero bow.
  const double R = 4000.0;
  const Map z = height_on_disc(kShapeGrid, 200.0, [R](double x, double y) { return (x * x - y * y) / (2 * R); });
  auto bw = bow_warp(z, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_TRUE(bw.ok());
  // Best-fit plane of a symmetric saddle is z = 0, so warp = 2 * 97^2 / (2R).
  EXPECT_NEAR(bw->warp_mm, 97.0 * 97.0 / R, 1e-9);
  // Points at 90/210/330 deg have heights -ra^2/(2R), ra^2/(4R), ra^2/(4R);
  // they form an equilateral triangle about the origin, so the plane's value
  // there is their mean, 0.
  EXPECT_NEAR(bw->bow_mm, 0.0, 2e-5);
}

TEST(BowWarp, RejectsBadOptionsAndMissingData) {
  const Map z = height_on_disc(kShapeGrid, 200.0, [](double, double) { return 0.0; });
  auto e = bow_warp(z, {.wafer_diameter_mm = 0.0});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "wafer_diameter");
  e = bow_warp(z, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 100.0});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "edge_exclusion");
  e = bow_warp(z, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = -1.0});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "edge_exclusion");
  e = bow_warp(z, {.wafer_diameter_mm = 200.0, .reference_search_mm = -1.0});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "reference_search");
  e = bow_warp(z, {.wafer_diameter_mm = 200.0, .center_fit_radius_mm = NAN});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "center_fit_radius");
  // Fewer than three samples: no reference of any kind is possible.
  Map two(kShapeGrid);
  two(kShapeGrid.nx / 2, kShapeGrid.ny / 2) = 0.0;
  two(kShapeGrid.nx / 2 + 1, kShapeGrid.ny / 2) = 0.0;
  e = bow_warp(two, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "height");
  EXPECT_EQ(e.error().code, ErrorCode::kDegenerate);
}

// Missing data degrades the bow reference, never refuses the wafer (a
// patterned wafer whose reference or centre die scatters). The paraboloid
// z = r^2 / (2R) has the same height all along the reference circle, so a
// reference point moved along it leaves the bow at -ra^2 / (2R); 2e-5 mm is
// the bilinear interpolation error bound of the test above.
const double kBowlR = 5000.0;
double bowl(double x, double y) { return (x * x + y * y) / (2 * kBowlR) + 1e-3 * x - 2e-3 * y + 0.1; }

Map with_hole(Map z, double cx, double cy, double radius) {
  for (int j = 0; j < z.grid.ny; ++j)
    for (int i = 0; i < z.grid.nx; ++i)
      if (std::hypot(z.grid.x(i) - cx, z.grid.y(j) - cy) <= radius) z(i, j) = kNaN;
  return z;
}

TEST(BowWarp, ReferencePointWithoutDataMovesAlongTheCircle) {
  const Map full = height_on_disc(kShapeGrid, 200.0, bowl);
  // A 4 mm hole on the first reference point, (0, 97) mm.
  const Map z = with_hole(full, 0.0, 97.0, 4.0);
  BowWarpOptions o{.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0};
  auto bw = bow_warp(z, o);
  ASSERT_TRUE(bw.ok()) << bw.error().message();
  EXPECT_EQ(bw->bow_reference, BowReference::kThreePointMoved);
  EXPECT_EQ(bw->center_source, CenterSource::kMeasured);
  ASSERT_EQ(bw->substitutions.size(), 1u);
  EXPECT_NE(bw->substitutions[0].find("(0.000, 97.000) mm"), std::string::npos) << bw->substitutions[0];
  EXPECT_TRUE(std::isnan(bw->requested_points[0].z_mm));
  const ReferencePoint& p = bw->reference_points[0];
  EXPECT_NEAR(std::hypot(p.x_mm, p.y_mm), 97.0, 1e-9) << "moved off the reference circle";
  const double moved = std::hypot(p.x_mm, p.y_mm - 97.0);
  // Bilinear reads data up to one node spacing inside the hole's rim.
  EXPECT_GT(moved, 4.0 - kShapeGrid.dx_mm);
  EXPECT_LE(moved, o.reference_search_mm);
  EXPECT_NEAR(bw->bow_mm, -97.0 * 97.0 / (2 * kBowlR), 2e-5);
  EXPECT_TRUE(std::isfinite(bw->warp_mm));
}

TEST(BowWarp, ReferencePointFarFromDataFallsBackToTheBestFitPlane) {
  const Map full = height_on_disc(kShapeGrid, 200.0, bowl);
  // A 20 mm hole on the second reference point: beyond the 12 mm search.
  const double t = 210.0 * std::numbers::pi / 180.0;
  const Map z = with_hole(full, 97.0 * std::cos(t), 97.0 * std::sin(t), 20.0);
  auto bw = bow_warp(z, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_TRUE(bw.ok()) << bw.error().message();
  EXPECT_EQ(bw->bow_reference, BowReference::kBestFitPlane);
  ASSERT_EQ(bw->substitutions.size(), 1u);
  EXPECT_NE(bw->substitutions[0].find("best-fit plane"), std::string::npos);
  // Bow is the centre above the best-fit plane of the analysed area.
  auto plane = fit_plane(apply_edge_exclusion(z, 200.0, 3.0));
  ASSERT_TRUE(plane.ok());
  EXPECT_NEAR(bw->bow_mm, bowl(0, 0) - plane->at(0, 0), 1e-12);
  EXPECT_LT(bw->bow_mm, 0.0);  // still concave up
  EXPECT_TRUE(std::isfinite(bw->warp_mm));
  // A requested three-point warp reference falls back too, and says so.
  auto bw3 = bow_warp(z, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0,
                          .warp_reference = WarpReference::kThreePoint});
  ASSERT_TRUE(bw3.ok());
  EXPECT_EQ(bw3->warp_reference, WarpReference::kBestFitPlane);
  EXPECT_EQ(bw3->substitutions.size(), 2u);
  EXPECT_DOUBLE_EQ(bw3->warp_mm, bw->warp_mm);

  // Data only on a 150 mm disc of a declared 200 mm wafer: no reference
  // point has data; the best-fit plane stands in for all three.
  const Map small = height_on_disc(kShapeGrid, 150.0, bowl);
  auto bs = bow_warp(small, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_TRUE(bs.ok()) << bs.error().message();
  EXPECT_EQ(bs->bow_reference, BowReference::kBestFitPlane);
  EXPECT_EQ(bs->substitutions.size(), 3u);
}

TEST(BowWarp, CentreWithoutDataFromALocalFit) {
  // The quadratic fit contains the surface, so the centre it gives is the
  // true one to rounding, and so is the bow.
  const Map full = height_on_disc(kShapeGrid, 200.0, bowl);
  auto ref = bow_warp(full, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_TRUE(ref.ok());
  const Map z = with_hole(full, 0.0, 0.0, 10.0);  // a 20 mm centre die
  auto bw = bow_warp(z, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_TRUE(bw.ok()) << bw.error().message();
  EXPECT_EQ(bw->center_source, CenterSource::kLocalFit);
  EXPECT_EQ(bw->bow_reference, BowReference::kThreePoint);
  EXPECT_NEAR(bw->center_height_mm, bowl(0, 0), 1e-9);
  EXPECT_NEAR(bw->bow_mm, ref->bow_mm, 1e-9);
  EXPECT_GT(bw->center_fit_radius_mm, 10.0);
  EXPECT_LE(bw->center_fit_radius_mm, 25.0);
  ASSERT_EQ(bw->substitutions.size(), 1u);
  EXPECT_NE(bw->substitutions[0].find("local quadratic fit"), std::string::npos);

  // A hole wider than the fit may reach: no bow, but warp still.
  const Map wide = with_hole(full, 0.0, 0.0, 30.0);
  auto bn = bow_warp(wide, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_TRUE(bn.ok()) << bn.error().message();
  EXPECT_EQ(bn->center_source, CenterSource::kNone);
  EXPECT_EQ(bn->bow_reference, BowReference::kNone);
  EXPECT_TRUE(std::isnan(bn->bow_mm));
  EXPECT_TRUE(std::isfinite(bn->warp_mm));
  // Data on one side only: the fit would extrapolate, so it is not made.
  Map half = full;
  for (int j = 0; j < kShapeGrid.ny; ++j)
    for (int i = 0; i < kShapeGrid.nx; ++i)
      if (kShapeGrid.x(i) < 0.5) half(i, j) = kNaN;
  auto bh = bow_warp(half, {.wafer_diameter_mm = 200.0, .edge_exclusion_mm = 3.0});
  ASSERT_TRUE(bh.ok()) << bh.error().message();
  EXPECT_EQ(bh->center_source, CenterSource::kNone);
}

TEST(Maps, EdgeExclusionCutsAtTheRadius) {
  const Map z = height_on_disc(kShapeGrid, 200.0, [](double, double) { return 1.0; });
  const Map e = apply_edge_exclusion(z, 200.0, 5.0);
  const int mid = kShapeGrid.nx / 2;  // x = 0 at mid
  EXPECT_TRUE(e.valid(mid + 190, mid));   // x = 95 mm: on the circle, kept
  EXPECT_FALSE(e.valid(mid + 191, mid));  // x = 95.5 mm: excluded
  EXPECT_TRUE(z.valid(mid + 191, mid));
  EXPECT_FALSE(e.valid(mid + 135, mid + 135));  // r = 95.5 mm
  EXPECT_TRUE(e.valid(mid + 134, mid + 134));   // r = 94.75 mm
  const Map all = apply_edge_exclusion(z, 200.0, 100.0);
  EXPECT_EQ(map_stats(all).count, 0u);
}

TEST(Maps, DifferenceNeedsOneGrid) {
  Map a(kShapeGrid, 2.0), b(kShapeGrid, 0.5);
  b(3, 4) = kNaN;
  auto d = difference(a, b);
  ASSERT_TRUE(d.ok());
  EXPECT_DOUBLE_EQ((*d)(0, 0), 1.5);
  EXPECT_TRUE(std::isnan((*d)(3, 4)));
  Grid shifted = kShapeGrid;
  shifted.x0_mm += 0.25;
  Map c(shifted, 0.0);
  auto e = difference(a, c);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "post");
  EXPECT_NE(e.error().reason.find("differs from the pre grid"), std::string::npos);
  Map coarse(Grid::centered(200.0, 1.0), 0.0);
  EXPECT_FALSE(difference(coarse, a).ok());
}

TEST(Maps, BilinearProfilesAndStats) {
  Grid g{-2.0, -1.0, 1.0, 0.5, 5, 5};  // x -2..2, y -1..1
  const Map m = height_on_disc(g, 100.0, [](double x, double y) { return 3.0 * x + 10.0 * y; });
  EXPECT_NEAR(sample_bilinear(m, 0.3, 0.2), 0.9 + 2.0, 1e-12);
  EXPECT_TRUE(std::isnan(sample_bilinear(m, 2.5, 0.0)));
  Map holed = m;
  holed(2, 2) = kNaN;  // (0, 0)
  EXPECT_TRUE(std::isnan(sample_bilinear(holed, 0.0, 0.0)));
  EXPECT_NEAR(sample_bilinear(holed, 0.5, 0.0), 3.0, 1e-12);  // only the valid corner (1, 0)
  const Profile px = profile_along_x(holed, 0.0);
  ASSERT_EQ(px.size(), 4u);  // the NaN column is skipped
  EXPECT_DOUBLE_EQ(px[0].first, -2.0);
  EXPECT_DOUBLE_EQ(px[0].second, -6.0);
  const Profile py = profile_along_y(m, 1.0);
  ASSERT_EQ(py.size(), 5u);
  EXPECT_NEAR(py[4].second, 3.0 + 10.0, 1e-12);
  const Profile mid = profile_along_x(m, 0.25);  // between rows: interpolated
  EXPECT_NEAR(mid[0].second, -6.0 + 2.5, 1e-12);
  const MapStats st = map_stats(m);
  EXPECT_EQ(st.count, 25u);
  EXPECT_NEAR(st.mean, 0.0, 1e-12);
  EXPECT_NEAR(st.pv(), 6.0 * 2 + 10.0 * 2, 1e-12);
  EXPECT_NEAR(mean_within(m, 1.0, 0.0, 0.6), 3.0, 1e-12);  // (1,0) and (1,+-0.5)
  EXPECT_TRUE(std::isnan(mean_within(m, 10.0, 0.0, 1.0)));
}

TEST(Report, ConvertsToReportingUnits) {
  BowWarp bw;
  bw.bow_mm = -0.0123;
  bw.warp_mm = 0.0456;
  SphereFit sf;
  sf.radius_mm = 1.25e5;
  sf.curvature_per_mm = 1.0 / 1.25e5;
  sf.residual_rms_mm = 2e-4;
  sf.residual_pv_mm = 1e-3;
  const ShapeReport r = shape_report(bw, sf);
  EXPECT_DOUBLE_EQ(r.bow_um, -12.3);
  EXPECT_DOUBLE_EQ(r.warp_um, 45.6);
  EXPECT_DOUBLE_EQ(r.radius_m, 125.0);
  EXPECT_DOUBLE_EQ(r.curvature_per_m, 1.0 / 125.0);
  EXPECT_DOUBLE_EQ(r.sphere_residual_rms_um, 0.2);
}

TEST(Maps, BoxSmoothKeepsRampsAndHolesAndCutsNoise) {
  const Grid g{-20.0, -20.0, 0.5, 0.5, 81, 81};
  Map ramp(g), noise(g);
  std::mt19937 rng(12345);
  std::uniform_real_distribution<double> uni(-0.5, 0.5);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      ramp(i, j) = 3.0 + 0.2 * g.x(i) - 0.1 * g.y(j);
      noise(i, j) = uni(rng);
    }
  ramp(40, 40) = kNaN;
  const Map s = box_smooth(ramp, 2.0);
  EXPECT_TRUE(std::isnan(s(40, 40)));
  // Interior nodes away from the hole: a linear field is unchanged.
  EXPECT_NEAR(s(20, 30), ramp(20, 30), 1e-12);
  // A 9 x 9 window of white noise: the spread falls by about 9.
  const Map n = box_smooth(noise, 2.0);
  double a = 0, b = 0;
  int c = 0;
  for (int j = 10; j < 70; ++j)
    for (int i = 10; i < 70; ++i) {
      a += noise(i, j) * noise(i, j);
      b += n(i, j) * n(i, j);
      ++c;
    }
  EXPECT_NEAR(std::sqrt(a / b), 9.0, 1.0);
  EXPECT_EQ(box_smooth(ramp, 0.0).v.size(), ramp.v.size());
}

}  // namespace
}  // namespace pmd
