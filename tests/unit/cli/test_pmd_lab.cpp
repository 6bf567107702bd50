// pmd-lab simulate/decode end to end, and every bad input it must survive: exit
// status 2, one line naming the file and the field, no partial output.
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

#include "dataset/dataset.hpp"
#include "dataset/images.hpp"

namespace pmd {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct Outcome {
  int status = -1;
  std::string out, err;
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class PmdLab : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("pmd_lab_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    fs::copy(fs::path(PMD_TEST_DATA) / "handmade", dir_ / "ds", fs::copy_options::recursive);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Outcome run(const std::string& args) {
    const fs::path o = dir_ / "stdout.txt", e = dir_ / "stderr.txt";
    const std::string cmd = std::string(PMD_LAB_PATH) + " " + args + " >" + o.string() + " 2>" + e.string();
    const int rc = std::system(cmd.c_str());
    Outcome r;
    r.status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
    r.out = slurp(o);
    r.err = slurp(e);
    return r;
  }

  json dataset_json() { return json::parse(slurp(dir_ / "ds" / "dataset.json")); }
  void write_dataset_json(const json& j) { std::ofstream(dir_ / "ds" / "dataset.json") << j.dump(1); }

  // Decoding the (possibly broken) dataset must fail cleanly with a message
  // naming dataset.json or the frame file, and the field.
  void expect_bad_input(const std::string& must_name) {
    const fs::path out = dir_ / "out";
    const Outcome r = run("decode " + (dir_ / "ds").string() + " --out " + out.string());
    EXPECT_EQ(r.status, 2) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find(must_name), std::string::npos) << "message: " << r.err << "should name: " << must_name;
    EXPECT_FALSE(fs::exists(out)) << "partial output left behind";
    for (const auto& e : fs::directory_iterator(dir_))
      EXPECT_EQ(e.path().filename().string().find("out.tmp"), std::string::npos) << e.path();
  }

  fs::path dir_;
};

double true_u(int x, int y) { return 100.0 + 57.3 * x + 3.1 * y; }
double true_v(int x, int y) { return 80.0 + 2.2 * x + 41.7 * y; }

TEST_F(PmdLab, DecodesTheHandMadeDataset) {
  const Outcome r = run("decode " + (dir_ / "ds").string() + " --out " + (dir_ / "dec").string());
  ASSERT_EQ(r.status, 0) << r.err;
  auto u = read_tiff(dir_ / "dec" / "u.tif");
  auto v = read_tiff(dir_ / "dec" / "v.tif");
  ASSERT_TRUE(u.ok() && v.ok());
  ASSERT_EQ(u->width, 40);
  double worst = 0;
  for (int y = 0; y < 30; ++y)
    for (int x = 0; x < 40; ++x) {
      ASSERT_TRUE(std::isfinite((*u)(x, y))) << x << "," << y;
      worst = std::max({worst, std::abs((*u)(x, y) - true_u(x, y)), std::abs((*v)(x, y) - true_v(x, y))});
    }
  EXPECT_LT(worst, 0.01);
  const json summary = json::parse(slurp(dir_ / "dec" / "summary.json"));
  EXPECT_EQ(summary["format"], "pmd-decode/1");
  EXPECT_EQ(summary["stats"]["valid"], 1200);
}

TEST_F(PmdLab, OurWriterAndTheOutsideToolDecodeTheSame) {
  // Read the outside tool's dataset, write it with our writer, decode both.
  auto ds = read_dataset(dir_ / "ds");
  ASSERT_TRUE(ds.ok()) << ds.error().message();
  auto frames = load_frames(dir_ / "ds", *ds);
  ASSERT_TRUE(frames.ok());
  for (auto& f : ds->frames) f.file = frame_file_name(f.shown);
  ASSERT_TRUE(write_dataset(dir_ / "ours", *ds, *frames).ok());
  ASSERT_EQ(run("decode " + (dir_ / "ds").string() + " --out " + (dir_ / "a").string()).status, 0);
  ASSERT_EQ(run("decode " + (dir_ / "ours").string() + " --out " + (dir_ / "b").string()).status, 0);
  for (const char* m : {"u.tif", "v.tif", "sigma_u.tif", "modulation.tif"}) {
    auto a = read_tiff(dir_ / "a" / m), b = read_tiff(dir_ / "b" / m);
    ASSERT_TRUE(a.ok() && b.ok());
    for (std::size_t i = 0; i < a->size(); ++i)
      ASSERT_TRUE(a->data[i] == b->data[i] || (std::isnan(a->data[i]) && std::isnan(b->data[i]))) << m << " " << i;
  }
}

TEST_F(PmdLab, SimulatedDatasetDecodes) {
  // A small scene: the default rig with a 20 x 12 pixel camera crop is not
  // meaningful, so use the real one but check only the plumbing here (the
  // accuracy is in tests/accuracy).
  std::ofstream(dir_ / "scene.json") << R"({"wafer": {"diameter_mm": 200.0},
    "surface": {"type": "sphere", "radius_mm": 100000.0}})";
  const Outcome s = run("simulate " + (dir_ / "scene.json").string() + " --out " + (dir_ / "sim").string());
  ASSERT_EQ(s.status, 0) << s.err;
  ASSERT_TRUE(fs::exists(dir_ / "sim" / "dataset.json"));
  const Outcome d = run("decode " + (dir_ / "sim").string() + " --out " + (dir_ / "simdec").string());
  ASSERT_EQ(d.status, 0) << d.err;
  const json summary = json::parse(slurp(dir_ / "simdec" / "summary.json"));
  EXPECT_GT(summary["valid_fraction"].get<double>(), 0.05);
  EXPECT_EQ(summary["stats"]["order_errors"], 0);
}

// A measurement dataset in which nothing reflects (the wafer is missing):
// process refuses it in one line that names the dataset's dataset.json and
// the field, and writes nothing.
TEST_F(PmdLab, ProcessOfADatasetWithNothingDecodedNamesItsDatasetJson) {
  std::ofstream(dir_ / "scene.json") << R"({"wafer": {"diameter_mm": 200.0}, "reflectance": 0.0,
    "surface": {"type": "sphere", "radius_mm": 100000.0}})";
  const Outcome s = run("simulate " + (dir_ / "scene.json").string() + " --out " + (dir_ / "dark").string());
  ASSERT_EQ(s.status, 0) << s.err;
  const Outcome r = run("process " + (dir_ / "dark").string() + " --out " + (dir_ / "out").string());
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find((dir_ / "dark" / "dataset.json").string() + ": frames: no pixel decoded"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "out"));
}

TEST_F(PmdLab, MissingDataset) {
  fs::remove_all(dir_ / "ds");
  expect_bad_input((dir_ / "ds").string());
}

TEST_F(PmdLab, MissingDatasetJson) {
  fs::remove(dir_ / "ds" / "dataset.json");
  expect_bad_input("dataset.json");
}

TEST_F(PmdLab, InvalidJson) {
  std::ofstream(dir_ / "ds" / "dataset.json") << "{ \"format\": ";
  expect_bad_input("dataset.json");
}

TEST_F(PmdLab, MissingKey) {
  json j = dataset_json();
  j["camera"].erase("K");
  write_dataset_json(j);
  expect_bad_input("dataset.json: camera.K");
}

TEST_F(PmdLab, WrongTypedKey) {
  json j = dataset_json();
  j["frames"][5]["period_px"] = "32";
  write_dataset_json(j);
  expect_bad_input("dataset.json: frames[5].period_px");
}

TEST_F(PmdLab, UnknownAxis) {
  json j = dataset_json();
  j["frames"][2]["axis"] = "w";
  write_dataset_json(j);
  expect_bad_input("dataset.json: frames[2].axis");
}

TEST_F(PmdLab, FewerThanThreeSteps) {
  json j = dataset_json();
  for (auto& f : j["frames"]) f["steps"] = 2;
  write_dataset_json(j);
  expect_bad_input("dataset.json: frames[0].steps");
}

TEST_F(PmdLab, CoarsestPeriodShorterThanTheScreen) {
  json j = dataset_json();
  j["screen"]["width_px"] = 5000;
  write_dataset_json(j);
  expect_bad_input(".period_px");
}

TEST_F(PmdLab, FrameOfMismatchedSize) {
  const json j = dataset_json();
  const std::string file = j["frames"][7]["file"];
  ASSERT_TRUE(write_frame_png(dir_ / "ds" / file, Image<std::uint16_t>(41, 30, 100), 12).ok());
  expect_bad_input(file);
}

TEST_F(PmdLab, MissingFrameFile) {
  const json j = dataset_json();
  const std::string file = j["frames"][3]["file"];
  fs::remove(dir_ / "ds" / file);
  expect_bad_input(file);
}

TEST_F(PmdLab, MissingStep) {
  json j = dataset_json();
  j["frames"].erase(j["frames"].begin() + 4);
  write_dataset_json(j);
  expect_bad_input("steps");
}

TEST_F(PmdLab, ExistingOutputSurvivesAFailedRun) {
  ASSERT_EQ(run("decode " + (dir_ / "ds").string() + " --out " + (dir_ / "keep").string()).status, 0);
  const std::string before = slurp(dir_ / "keep" / "summary.json");
  json j = dataset_json();
  j["frames"][0]["axis"] = "x";
  write_dataset_json(j);
  const Outcome r = run("decode " + (dir_ / "ds").string() + " --out " + (dir_ / "keep").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_EQ(slurp(dir_ / "keep" / "summary.json"), before);
}

TEST_F(PmdLab, BadArgumentsAreOneLine) {
  const Outcome r = run("decode");
  EXPECT_EQ(r.status, 2);
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  const Outcome s = run("simulate " + (dir_ / "nope.json").string() + " --out " + (dir_ / "x").string());
  EXPECT_EQ(s.status, 2);
  EXPECT_NE(s.err.find("nope.json"), std::string::npos) << s.err;
  EXPECT_FALSE(fs::exists(dir_ / "x"));
}

}  // namespace
}  // namespace pmd
