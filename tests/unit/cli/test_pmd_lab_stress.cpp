// pmd-lab integrate / stress / process on bad input: exit 2, one
// line naming the argument or field, never a crash or a NaN-filled success.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "dataset/images.hpp"
#include "pipeline/result_io.hpp"
#include "pipeline/stress.hpp"

namespace pmd {
namespace {

namespace fs = std::filesystem;

struct Outcome {
  int status = -1;
  std::string err;
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class LabStress : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("pmd_lab_stress_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Outcome run(const std::string& args) {
    const fs::path e = dir_ / "stderr.txt";
    const std::string cmd = std::string(PMD_LAB_PATH) + " " + args + " >/dev/null 2>" + e.string();
    const int rc = std::system(cmd.c_str());
    return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(e)};
  }
  void expect_bad(const std::string& args, const std::string& must_name, const fs::path& out) {
    const Outcome r = run(args);
    EXPECT_EQ(r.status, 2) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find(must_name), std::string::npos) << r.err << " should name " << must_name;
    EXPECT_FALSE(fs::exists(out)) << "output written on bad input";
  }

  // A result directory holding a sphere of curvature k (1/mm) on a disc.
  fs::path result(const std::string& name, const Grid& g, double k) {
    MeasurementResult m;
    m.grid = g;
    m.height = m.slope_x = m.slope_y = Map(g);
    m.curvature.kx = m.curvature.ky = m.curvature.mean = m.curvature.gaussian = m.curvature.k1 = m.curvature.k2 =
        m.curvature.twist = Map(g);
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double x = g.x(i), y = g.y(j);
        if (x * x + y * y > 0.25 * 100 * 100) continue;
        m.height(i, j) = 0.5 * k * (x * x + y * y);
        m.curvature.kx(i, j) = m.curvature.ky(i, j) = m.curvature.mean(i, j) = k;
      }
    const fs::path d = dir_ / name;
    fs::create_directories(d);
    EXPECT_TRUE(write_measurement_files(d, m, {{"options", {{"diameter_mm", 100.0}}}}).ok());
    return d;
  }

  fs::path dir_;
};

const Grid kGrid{-50.0, -50.0, 1.0, 1.0, 101, 101};

TEST_F(LabStress, StressOfTwoResults) {
  const fs::path pre = result("pre", kGrid, 0.0), post = result("post", kGrid, 1e-5);
  const Outcome r = run("stress --pre " + pre.string() + " --post " + post.string() + " --out " + (dir_ / "s").string() +
                        " --substrate-thickness-um 725 --film-thickness-nm 620 --material si100");
  ASSERT_EQ(r.status, 0) << r.err;
  const auto j = nlohmann::json::parse(slurp(dir_ / "s" / "summary.json"));
  // sigma = M t_s^2 / (6 t_f) * dk = 180.5e9 * 0.725^2 / (6 * 620e-6) * 1e-5 Pa
  const double expect = 180.5e9 * 0.725 * 0.725 / (6 * 620e-6) * 1e-5 / 1e6;
  EXPECT_NEAR(j["metrics"]["stress_x_center_mpa"].get<double>(), expect, 1e-6 * expect);
  EXPECT_TRUE(fs::exists(dir_ / "s" / "stress_x.png"));
  EXPECT_TRUE(fs::exists(dir_ / "s" / "midline_profiles.csv"));
}

TEST_F(LabStress, PostOnAnotherGrid) {
  const fs::path pre = result("pre", kGrid, 0.0);
  const fs::path post = result("post", Grid{-50.0, -50.0, 0.5, 0.5, 201, 201}, 1e-5);
  expect_bad("stress --pre " + pre.string() + " --post " + post.string() + " --out " + (dir_ / "s").string() +
                 " --substrate-thickness-um 725 --film-thickness-nm 620 --material si100",
             post.string() + ": grid differs", dir_ / "s");
}

TEST_F(LabStress, ThicknessAndPoisson) {
  const fs::path pre = result("pre", kGrid, 0.0), post = result("post", kGrid, 1e-5);
  const std::string base = "stress --pre " + pre.string() + " --post " + post.string() + " --out " + (dir_ / "s").string();
  expect_bad(base + " --substrate-thickness-um 0 --film-thickness-nm 620 --material si100", "--substrate-thickness-um",
             dir_ / "s");
  expect_bad(base + " --substrate-thickness-um 725 --film-thickness-nm -5 --material si100", "--film-thickness-nm",
             dir_ / "s");
  for (const char* nu : {"0.5", "-1", "0.7", "-3"})
    expect_bad(base + " --substrate-thickness-um 725 --film-thickness-nm 620 --youngs-gpa 169 --poisson " + nu,
               "--poisson", dir_ / "s");
  expect_bad(base + " --substrate-thickness-um 725 --film-thickness-nm 620 --youngs-gpa 169", "--poisson", dir_ / "s");
  expect_bad(base + " --substrate-thickness-um 725 --film-thickness-nm 620", "--biaxial-modulus-gpa", dir_ / "s");
  expect_bad(base + " --substrate-thickness-um 725 --film-thickness-nm 620 --material unobtainium", "--material",
             dir_ / "s");
}

// --stress-model: stoney or nonlocal; nonlocal needs a Poisson ratio (the
// biaxial modulus alone has none).
TEST_F(LabStress, StressModel) {
  const fs::path pre = result("pre", kGrid, 0.0), post = result("post", kGrid, 1e-5);
  const std::string base = "stress --pre " + pre.string() + " --post " + post.string() + " --out " + (dir_ / "s").string() +
                           " --substrate-thickness-um 725 --film-thickness-nm 620";
  expect_bad(base + " --material si100 --stress-model finite-element", "--stress-model", dir_ / "s");
  expect_bad(base + " --biaxial-modulus-gpa 180.5 --stress-model nonlocal", "--stress-model", dir_ / "s");
}

TEST_F(LabStress, MissingResult) {
  const fs::path pre = result("pre", kGrid, 0.0);
  expect_bad("stress --pre " + pre.string() + " --post " + (dir_ / "nope").string() + " --out " + (dir_ / "s").string() +
                 " --substrate-thickness-um 725 --film-thickness-nm 620 --material si100",
             (dir_ / "nope").string(), dir_ / "s");
}

// integrate ---------------------------------------------------------------

void write_slopes(const fs::path& sx, const fs::path& sy, int w, int h, bool all_nan, bool two_islands) {
  Image<float> a(w, h), b(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const bool gap = two_islands && x == w / 2;
      const float nan = std::numeric_limits<float>::quiet_NaN();
      a(x, y) = all_nan || gap ? nan : 0.01f * static_cast<float>(x);
      b(x, y) = all_nan || gap ? nan : -0.02f * static_cast<float>(y);
    }
  EXPECT_TRUE(write_tiff(sx, a).ok());
  EXPECT_TRUE(write_tiff(sy, b).ok());
}

TEST_F(LabStress, IntegrateAParaboloid) {
  write_slopes(dir_ / "sx.tif", dir_ / "sy.tif", 40, 30, false, false);
  const Outcome r = run("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                        " --dx 1 --dy 1 --out " + (dir_ / "z.tif").string());
  ASSERT_EQ(r.status, 0) << r.err;
  auto z = read_map_with_sidecar(dir_ / "z.tif");
  ASSERT_TRUE(z.ok()) << z.error().message();
  // z = 0.005 x^2 - 0.01 y^2 up to a constant: check a difference.
  EXPECT_NEAR((*z)(30, 10) - (*z)(10, 10), 0.005 * (900 - 100), 1e-4);
  EXPECT_NEAR((*z)(10, 20) - (*z)(10, 10), -0.01 * (400 - 100), 1e-4);
}

TEST_F(LabStress, IntegrateBadInput) {
  write_slopes(dir_ / "nan_x.tif", dir_ / "nan_y.tif", 40, 30, true, false);
  write_slopes(dir_ / "sx.tif", dir_ / "sy.tif", 40, 30, false, false);
  write_slopes(dir_ / "big_x.tif", dir_ / "big_y.tif", 41, 30, false, false);
  const fs::path out = dir_ / "z.tif";
  expect_bad("integrate --sx " + (dir_ / "nan_x.tif").string() + " --sy " + (dir_ / "nan_y.tif").string() +
                 " --dx 1 --dy 1 --out " + out.string(),
             "nan_x.tif", out);
  expect_bad("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                 " --dx 0 --dy 1 --out " + out.string(),
             "--dx", out);
  expect_bad("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                 " --dx 1 --dy -2 --out " + out.string(),
             "--dy", out);
  expect_bad("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "big_y.tif").string() +
                 " --dx 1 --dy 1 --out " + out.string(),
             "big_y.tif", out);
  expect_bad("integrate --sx " + (dir_ / "missing.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                 " --dx 1 --dy 1 --out " + out.string(),
             "missing.tif", out);
  expect_bad("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                 " --dx 1 --dy 1 --method magic --out " + out.string(),
             "method", out);
}

TEST_F(LabStress, IntegrateIslandsKeepsTheSeedIslandAndSaysSo) {
  write_slopes(dir_ / "sx.tif", dir_ / "sy.tif", 40, 30, false, true);
  const Outcome r = run("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                        " --dx 1 --dy 1 --seed-col 5 --seed-row 5 --out " + (dir_ / "z.tif").string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("island"), std::string::npos) << r.err;
  auto z = read_map_with_sidecar(dir_ / "z.tif");
  ASSERT_TRUE(z.ok());
  EXPECT_NEAR((*z)(5, 5), 0.0, 1e-12);
  EXPECT_TRUE(std::isnan((*z)(30, 5)));  // the other island: no height relation to the seed
}

TEST_F(LabStress, IntegrateIslandsRejectedOnRequest) {
  write_slopes(dir_ / "sx.tif", dir_ / "sy.tif", 40, 30, false, true);
  const fs::path out = dir_ / "z.tif";
  expect_bad("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                 " --dx 1 --dy 1 --islands reject --out " + out.string(),
             "sx.tif (mask)", out);
  expect_bad("integrate --sx " + (dir_ / "sx.tif").string() + " --sy " + (dir_ / "sy.tif").string() +
                 " --dx 1 --dy 1 --islands maybe --out " + out.string(),
             "--islands", out);
}

TEST_F(LabStress, ProcessBadOptions) {
  const fs::path ds = fs::path(PMD_TEST_DATA) / "handmade";
  expect_bad("process " + ds.string() + " --out " + (dir_ / "r").string() + " --grid-mm 0", "grid_mm", dir_ / "r");
  expect_bad("process " + ds.string() + " --out " + (dir_ / "r").string() + " --iterations 0", "iterations",
             dir_ / "r");
  expect_bad("process " + ds.string() + " --out " + (dir_ / "r").string() + " --integrator magic", "method",
             dir_ / "r");
  // A calibration that is missing, or not a calibration: refused, naming it.
  expect_bad("process " + ds.string() + " --out " + (dir_ / "r").string() + " --calibration " +
                 (dir_ / "nope.json").string(),
             "nope.json", dir_ / "r");
  std::ofstream(dir_ / "cal.json") << R"({"format": "pmd-calibration/1", "camera": {"width": 40}})";
  expect_bad("process " + ds.string() + " --out " + (dir_ / "r").string() + " --calibration " +
                 (dir_ / "cal.json").string(),
             "cal.json", dir_ / "r");
}

// Large deflections: a film that bends a 300 mm wafer
// by more than half its thickness is warned about, with the deflection and
// the parameter in the summary; a thin film's is reported without a warning.
TEST(StressStep, ALargeDeflectionIsWarnedAboutWithItsParameter) {
  const Grid g = Grid::centered(300.0, 2.0);
  auto stored = [&](double kappa_per_mm) {
    StoredMeasurement m;
    m.grid = g;
    m.height = Map(g);
    for (Map* k : {&m.curvature.kx, &m.curvature.ky, &m.curvature.mean, &m.curvature.twist}) *k = Map(g);
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double x = g.x(i), y = g.y(j);
        if (x * x + y * y > 150.0 * 150.0) continue;
        const std::size_t k = g.index(i, j);
        m.height.v[k] = 0.5 * kappa_per_mm * (x * x + y * y);
        m.curvature.kx.v[k] = m.curvature.ky.v[k] = m.curvature.mean.v[k] = kappa_per_mm;
        m.curvature.twist.v[k] = 0.0;
      }
    m.summary = nlohmann::json::object();
    return m;
  };
  const StoneyInputs in{180.5e9, 0.775, 5e-3};  // 5 um of film on 775 um Si(100)
  // delta kappa 5e-5 1/mm: 0.5 * 5e-5 * 150^2 = 0.5625 mm, 0.726 of 0.775 mm.
  auto big = stress_step(stored(0.0), stored(5e-5), in, 0.0, 15.0, "post");
  ASSERT_TRUE(big.ok()) << big.error().message();
  EXPECT_NEAR(big->deflection_mm, 0.5625, 1e-6);
  EXPECT_NEAR(big->deflection_parameter, 0.5625 / 0.775, 1e-6);
  ASSERT_EQ(big->warnings.size(), 1u);
  EXPECT_NE(big->warnings[0].find("large deflection"), std::string::npos) << big->warnings[0];
  const nlohmann::json j = stress_step_json(*big);
  EXPECT_NEAR(j["large_deflection"]["parameter"].get<double>(), 0.5625 / 0.775, 1e-6);
  EXPECT_EQ(j["large_deflection"]["limit"].get<double>(), kLargeDeflectionLimit);
  // delta kappa 5e-6 1/mm: 56 um, 0.073 of the thickness.
  auto small = stress_step(stored(0.0), stored(5e-6), in, 0.0, 15.0, "post");
  ASSERT_TRUE(small.ok());
  EXPECT_NEAR(small->deflection_parameter, 0.05625 / 0.775, 1e-6);
  EXPECT_TRUE(small->warnings.empty());
}

}  // namespace
}  // namespace pmd
