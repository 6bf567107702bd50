#include <gtest/gtest.h>

#include <cmath>
#include <algorithm>
#include <cstdio>

#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/report.hpp"
#include "metrology/analysis/stoney.hpp"
#include "must.hpp"
#include "synth.hpp"

namespace pmd {
namespace {

using test::slopes_on_disc;
using test::sphere_slopes;

constexpr double kDiameter = 200.0;     // mm
constexpr double kTs = 0.725;           // mm (725 um)
constexpr double kTf = 620e-6;          // mm (620 nm)
const Grid kStoneyGrid = Grid::centered(kDiameter, 0.5);

CurvatureMaps sphere_curvature(double R) {
  const auto s = slopes_on_disc(kStoneyGrid, kDiameter, [R](double x, double y, double* a, double* b) {
    if (std::isinf(R)) {
      *a = 2e-4;  // a flat but tilted bare wafer
      *b = -1e-4;
    } else {
      sphere_slopes(R, x, y, a, b);
    }
  });
  return test::must(curvature_from_slopes(s.sx, s.sy, {}), "curvature_from_slopes");
}

StoneyInputs si100_inputs() {
  return {test::must(biaxial_modulus_pa("si100"), "biaxial_modulus_pa"), kTs, kTf};
}

double max_rel_dev(const Map& m, double truth) {
  double e = 0;
  for (double v : m.v)
    if (std::isfinite(v)) e = std::max(e, std::abs(v / truth - 1.0));
  return e;
}

TEST(Materials, TableAndYoungsPoisson) {
  EXPECT_DOUBLE_EQ(*biaxial_modulus_pa("si100"), 180.5e9);
  EXPECT_DOUBLE_EQ(*biaxial_modulus_pa("Si(100)"), 180.5e9);
  EXPECT_DOUBLE_EQ(*biaxial_modulus_pa("si111"), 229e9);
  EXPECT_DOUBLE_EQ(*biaxial_modulus_pa("SI-111"), 229e9);
  EXPECT_EQ(substrate_materials().size(), 7u);
  // The other substrates, each against the constants docs/analysis.md
  // cites (GPa): the table's number is the formula's, to its 0.1 GPa.
  const auto cubic100 = [](double c11, double c12) { return c11 + c12 - 2 * c12 * c12 / c11; };
  const auto cplane = [](double c11, double c12, double c13, double c33) { return c11 + c12 - 2 * c13 * c13 / c33; };
  EXPECT_NEAR(*biaxial_modulus_pa("4H-SiC") * 1e-9, cplane(507, 108, 52, 547), 0.05);
  EXPECT_NEAR(*biaxial_modulus_pa("GaAs(100)") * 1e-9, cubic100(118.8, 53.8), 0.05);
  EXPECT_NEAR(*biaxial_modulus_pa("sapphire-c") * 1e-9, cplane(497.6, 162.6, 117.2, 501.8), 0.05);
  EXPECT_NEAR(*biaxial_modulus_pa("fused silica") * 1e-9, 72.7 / (1 - 0.16), 0.05);
  EXPECT_NEAR(*biaxial_modulus_pa("borosilicate") * 1e-9, 64.0 / (1 - 0.20), 0.05);
  // Si(100) by the same formula from its own constants (c11 165.7, c12 63.9).
  EXPECT_NEAR(*biaxial_modulus_pa("si100") * 1e-9, cubic100(165.7, 63.9), 0.25);
  auto unknown = biaxial_modulus_pa("gaas");
  ASSERT_FALSE(unknown.ok());
  EXPECT_EQ(unknown.error().field, "material");
  EXPECT_NE(unknown.error().reason.find("si100"), std::string::npos);
  // The paper's substrate: E = 169 GPa, nu = 0.25.
  EXPECT_NEAR(*biaxial_modulus_pa(169e9, 0.25), 225.333333e9, 1e3);
  auto e = biaxial_modulus_pa(169e9, 0.5);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "poisson");
  e = biaxial_modulus_pa(169e9, -1.0);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "poisson");
  e = biaxial_modulus_pa(169e9, std::nan(""));
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "poisson");
  EXPECT_TRUE(biaxial_modulus_pa(169e9, -0.9).ok());
  e = biaxial_modulus_pa(0.0, 0.25);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "youngs");
  e = biaxial_modulus_pa(-1e9, 0.25);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "youngs");
}

TEST(Stoney, FlatToSphereMatchesTheClosedForm) {
  const double R = 1.0e5;  // mm (100 m)
  const StoneyInputs in = si100_inputs();
  const double expected = in.biaxial_modulus_pa * kTs * kTs / (6.0 * kTf * R);  // Pa
  const CurvatureMaps pre = sphere_curvature(INFINITY), post = sphere_curvature(R);
  auto s = stoney_stress(pre, post, in);
  ASSERT_TRUE(s.ok()) << s.error().message();
  EXPECT_LT(max_rel_dev(s->sigma_x, expected), 1e-6);
  EXPECT_LT(max_rel_dev(s->sigma_y, expected), 1e-6);
  EXPECT_LT(max_rel_dev(s->sigma_mean, expected), 1e-6);
  auto sum = summarize_stress(*s);
  ASSERT_TRUE(sum.ok());
  EXPECT_NEAR(sum->stress_x_center_mpa / (expected * 1e-6), 1.0, 1e-6);
  EXPECT_NEAR(sum->stress_mean_mpa / (expected * 1e-6), 1.0, 1e-6);
  std::printf("Stoney Si(100) 725 um / 620 nm, R = 100 m: %.6f MPa (closed form %.6f MPa), worst node %.2e relative\n",
              sum->stress_mean_mpa, expected * 1e-6,
              std::max({max_rel_dev(s->sigma_x, expected), max_rel_dev(s->sigma_y, expected),
                        max_rel_dev(s->sigma_mean, expected)}));
}

TEST(Stoney, Recovers240MPaFromABowedBareWafer) {
  const StoneyInputs in = si100_inputs();
  const double sigma = 240e6;                            // Pa, tensile
  const double dk = sigma / stoney_factor_pa_mm(in);     // 1/mm
  const double R_pre = -5.0e4;                           // bare wafer already convex, 50 m
  const double R_post = 1.0 / (1.0 / R_pre + dk);
  std::printf("240 MPa on Si(100) 725 um / 620 nm: delta kappa = %.4g 1/m, R_post = %.2f m\n", dk * 1e3,
              R_post * 1e-3);
  auto s = stoney_stress(sphere_curvature(R_pre), sphere_curvature(R_post), in);
  ASSERT_TRUE(s.ok());
  auto sum = summarize_stress(*s, {.center_radius_mm = 5.0});
  ASSERT_TRUE(sum.ok());
  EXPECT_NEAR(sum->stress_x_center_mpa, 240.0, 240.0 * 1e-6);
  EXPECT_NEAR(sum->stress_y_center_mpa, 240.0, 240.0 * 1e-6);
  EXPECT_NEAR(sum->stress_mean_center_mpa, 240.0, 240.0 * 1e-6);
  EXPECT_NEAR(sum->stress_mean_mpa, 240.0, 240.0 * 1e-6);
  EXPECT_NEAR(sum->stress_x_mean_mpa, 240.0, 240.0 * 1e-6);
  EXPECT_LT(sum->stress_mean_std_mpa, 1e-3);
  // FLX-style midline profiles: NaN-free, all 240 MPa, the full diameter
  // but the two rim nodes (11 samples in their window, fewer than 13).
  ASSERT_EQ(sum->profile_x_mpa.size(), static_cast<std::size_t>(kStoneyGrid.nx - 2));
  ASSERT_EQ(sum->profile_y_mpa.size(), static_cast<std::size_t>(kStoneyGrid.ny - 2));
  EXPECT_DOUBLE_EQ(sum->profile_x_mpa.front().first, -99.5);
  EXPECT_DOUBLE_EQ(sum->profile_y_mpa.back().first, 99.5);
  for (const auto& [pos, v] : sum->profile_x_mpa) EXPECT_NEAR(v, 240.0, 1e-3) << pos;
  for (const auto& [pos, v] : sum->profile_y_mpa) EXPECT_NEAR(v, 240.0, 1e-3) << pos;
  // Compressive film: the same change the other way round.
  auto c = stoney_stress(sphere_curvature(R_post), sphere_curvature(R_pre), in);
  ASSERT_TRUE(c.ok());
  EXPECT_NEAR(summarize_stress(*c)->stress_mean_mpa, -240.0, 1e-3);
}

TEST(Stoney, AnisotropicStressFromKxAndKy) {
  // Post wafer a toroid: Kx = 1/Rx, Ky = 1/Ry -> sigma_x != sigma_y.
  const double Rx = 8e4, Ry = 1.6e5;
  const auto s = slopes_on_disc(kStoneyGrid, kDiameter, [&](double x, double y, double* a, double* b) {
    *a = x / Rx;
    *b = y / Ry;
  });
  auto post = curvature_from_slopes(s.sx, s.sy, {});
  ASSERT_TRUE(post.ok());
  const StoneyInputs in = si100_inputs();
  auto st = stoney_stress(sphere_curvature(INFINITY), *post, in);
  ASSERT_TRUE(st.ok());
  auto sum = summarize_stress(*st);
  ASSERT_TRUE(sum.ok());
  const double f = stoney_factor_pa_mm(in) * 1e-6;
  EXPECT_NEAR(sum->stress_x_center_mpa, f / Rx, 1e-5 * f / Rx);
  EXPECT_NEAR(sum->stress_y_center_mpa, f / Ry, 1e-5 * f / Ry);
  EXPECT_NEAR(sum->stress_mean_center_mpa, 0.5 * f * (1 / Rx + 1 / Ry), 1e-5 * f / Rx);
}

// Principal stresses: a film whose curvature change is
// a quadric with principal curvatures 1/Ra and 1/Rb turned by theta gives
// sigma_1 = f/Ra, sigma_2 = f/Rb and the angle theta, at every node; a
// uniform film (a sphere) gives sigma_1 = sigma_2 = sigma_mean.
TEST(Stoney, PrincipalStressesAndTheirDirectionFromTheCurvatureTensor) {
  const double Ra = 60000.0, Rb = 150000.0;  // mm, 1/Ra > 1/Rb
  for (double theta_deg : {0.0, 25.0, 70.0, -40.0, 90.0}) {
    SCOPED_TRACE(theta_deg);
    const double t = theta_deg * 3.14159265358979323846 / 180.0, c = std::cos(t), sn = std::sin(t);
    // z = (x'^2 / Ra + y'^2 / Rb) / 2 with x' along theta: a Hessian
    // Q = R diag(1/Ra, 1/Rb) R^T.
    const double qxx = c * c / Ra + sn * sn / Rb, qyy = sn * sn / Ra + c * c / Rb, qxy = c * sn * (1 / Ra - 1 / Rb);
    const auto s = slopes_on_disc(kStoneyGrid, kDiameter, [&](double x, double y, double* a, double* b) {
      *a = qxx * x + qxy * y;
      *b = qxy * x + qyy * y;
    });
    const CurvatureMaps post = test::must(curvature_from_slopes(s.sx, s.sy, {}), "post");
    const CurvatureMaps pre = sphere_curvature(INFINITY);
    const StressMaps m = test::must(stoney_stress(pre, post, si100_inputs()), "stoney_stress");
    const double f = stoney_factor_pa_mm(si100_inputs());
    int checked = 0;
    for (int j = 0; j < kStoneyGrid.ny; ++j)
      for (int i = 0; i < kStoneyGrid.nx; ++i) {
        if (std::hypot(kStoneyGrid.x(i), kStoneyGrid.y(j)) > 60.0 || !m.sigma_1.valid(i, j)) continue;
        // The slopes reach 1e-3: Kx = L/E differs from the Hessian by that squared.
        EXPECT_NEAR(m.sigma_1(i, j), f / Ra, 1e-5 * f / Ra);
        EXPECT_NEAR(m.sigma_2(i, j), f / Rb, 1e-5 * f / Ra);
        // A direction, not a vector: -90 and 90 deg are one axis.
        EXPECT_GT(m.angle_deg(i, j), -90.0);
        EXPECT_LE(m.angle_deg(i, j), 90.0);
        EXPECT_NEAR(std::remainder(m.angle_deg(i, j) - theta_deg, 180.0), 0.0, 0.01);
        ++checked;
      }
    EXPECT_GT(checked, 10000);
  }
  // A uniform film: no preferred direction, both principal values the mean.
  const StressMaps u = test::must(stoney_stress(sphere_curvature(INFINITY), sphere_curvature(50000.0), si100_inputs()), "sphere");
  const int ic = kStoneyGrid.nx / 2, jc = kStoneyGrid.ny / 2;
  EXPECT_NEAR(u.sigma_1(ic, jc), u.sigma_mean(ic, jc), 1e-6 * std::abs(u.sigma_mean(ic, jc)));
  EXPECT_NEAR(u.sigma_2(ic, jc), u.sigma_mean(ic, jc), 1e-6 * std::abs(u.sigma_mean(ic, jc)));
  // Without twist maps (a stored result of before): the principal maps are NaN.
  CurvatureMaps no_twist = sphere_curvature(50000.0);
  no_twist.twist = Map();
  const StressMaps n = test::must(stoney_stress(sphere_curvature(INFINITY), no_twist, si100_inputs()), "no twist");
  EXPECT_FALSE(n.sigma_1.valid(ic, jc));
  EXPECT_TRUE(n.sigma_x.valid(ic, jc));
}

TEST(Stoney, RejectsBadInputsNamingTheField) {
  const CurvatureMaps flat = sphere_curvature(INFINITY), bent = sphere_curvature(1e5);
  StoneyInputs in = si100_inputs();
  const auto field_of = [&](const StoneyInputs& x) {
    auto r = stoney_stress(flat, bent, x);
    return r.ok() ? std::string("ok") : r.error().field;
  };
  EXPECT_EQ(field_of(in), "ok");
  EXPECT_EQ(field_of({in.biaxial_modulus_pa, 0.0, kTf}), "substrate_thickness");
  EXPECT_EQ(field_of({in.biaxial_modulus_pa, -0.7, kTf}), "substrate_thickness");
  EXPECT_EQ(field_of({in.biaxial_modulus_pa, 725.0, kTf}), "substrate_thickness");  // um given as mm
  EXPECT_EQ(field_of({in.biaxial_modulus_pa, kTs, 0.0}), "film_thickness");
  EXPECT_EQ(field_of({in.biaxial_modulus_pa, kTs, -1e-4}), "film_thickness");
  EXPECT_EQ(field_of({in.biaxial_modulus_pa, kTs, 1.0}), "film_thickness");
  EXPECT_EQ(field_of({0.0, kTs, kTf}), "biaxial_modulus");
  EXPECT_EQ(field_of({std::nan(""), kTs, kTf}), "biaxial_modulus");

  // Mismatched grids.
  CurvatureMaps coarse;
  const Grid g1 = Grid::centered(kDiameter, 1.0);
  for (Map* m : {&coarse.kx, &coarse.ky, &coarse.mean}) *m = Map(g1, 0.0);
  auto e = stoney_stress(flat, coarse, in);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "post");
  EXPECT_NE(e.error().reason.find("differs from the pre grid"), std::string::npos);
  // Inconsistent maps inside one CurvatureMaps.
  CurvatureMaps broken = bent;
  broken.ky = Map(g1, 0.0);
  e = stoney_stress(flat, broken, in);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "post.ky");

  // All-NaN.
  CurvatureMaps empty;
  for (Map* m : {&empty.kx, &empty.ky, &empty.mean}) *m = Map(kStoneyGrid);
  e = stoney_stress(flat, empty, in);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "post");
  EXPECT_EQ(e.error().code, ErrorCode::kDegenerate);
  e = stoney_stress(empty, bent, in);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "pre");
  // Both have data, but not on the same nodes.
  CurvatureMaps left = bent, right = bent;
  for (int j = 0; j < kStoneyGrid.ny; ++j)
    for (int i = 0; i < kStoneyGrid.nx; ++i) {
      Map& m = (kStoneyGrid.x(i) < 0 ? right : left).mean;
      m(i, j) = kNaN;
    }
  e = stoney_stress(left, right, in);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "post");
  EXPECT_NE(e.error().reason.find("both"), std::string::npos);
  EXPECT_FALSE(stoney_stress(CurvatureMaps{}, bent, in).ok());

  // The single-map form and the summary.
  auto one = stoney_stress(Map(kStoneyGrid), in);
  ASSERT_FALSE(one.ok());
  EXPECT_EQ(one.error().field, "curvature_change");
  auto ok = stoney_stress(Map(kStoneyGrid, 1e-5), in);
  ASSERT_TRUE(ok.ok());
  EXPECT_NEAR(ok->v[0], stoney_factor_pa_mm(in) * 1e-5, 1e-9);
  StressMaps nan_maps{Map(kStoneyGrid), Map(kStoneyGrid), Map(kStoneyGrid), Map(kStoneyGrid), Map(kStoneyGrid), Map(kStoneyGrid), {}};
  auto sum = summarize_stress(nan_maps);
  ASSERT_FALSE(sum.ok());
  EXPECT_EQ(sum.error().field, "stress");
  auto good = stoney_stress(flat, bent, in);
  ASSERT_TRUE(good.ok());
  sum = summarize_stress(*good, {.center_radius_mm = -1});
  ASSERT_FALSE(sum.ok());
  EXPECT_EQ(sum.error().field, "center_radius");
}

TEST(Report, CurvatureSummaryInPerMetre) {
  const CurvatureSummary s = summarize_curvature(sphere_curvature(2.0e4), 5.0);  // 20 m
  EXPECT_NEAR(s.mean_center_per_m, 0.05, 0.05 * 1e-6);
  EXPECT_NEAR(s.kx_mean_per_m, 0.05, 0.05 * 1e-6);
  EXPECT_LT(s.mean_std_per_m, 1e-6);
}

}  // namespace
}  // namespace pmd
