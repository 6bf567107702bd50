// Files named inside datasets and results stay inside their directory.
#include "dataset/paths.hpp"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "pipeline/result_io.hpp"

namespace pmd {
namespace {

namespace fs = std::filesystem;

Status inside(const std::string& f) { return check_inside_directory(f, "frames[0].file", "dataset"); }

TEST(InsideDirectory, AcceptsRelativePathsThatStayInside) {
  EXPECT_TRUE(inside("frames/u_T4080_n3.png").ok());
  EXPECT_TRUE(inside("x.png").ok());
  EXPECT_TRUE(inside("./frames/x.png").ok());
  // ".." that comes back stays inside; ".." inside a name is no component.
  EXPECT_TRUE(inside("frames/../frames/x.png").ok());
  EXPECT_TRUE(inside("frames/a..b.png").ok());
}

TEST(InsideDirectory, RefusesAbsolutePathsAndEscapes) {
  struct Case {
    const char* file;
    const char* why;
  };
  for (const Case& c : {Case{"/etc/passwd", "absolute"}, Case{"../other/frame.png", "climbs out"},
                        Case{"frames/../../x.png", "climbs out"}, Case{"..", "climbs out"},
                        Case{"frames/..", "directory itself"}, Case{".", "directory itself"},
                        Case{"", "must not be empty"}}) {
    const Status s = inside(c.file);
    ASSERT_FALSE(s.ok()) << c.file;
    EXPECT_EQ(s.error().field, "frames[0].file") << c.file;
    EXPECT_NE(s.error().reason.find(c.why), std::string::npos) << c.file << ": " << s.error().reason;
  }
  EXPECT_FALSE(inside(std::string("frames/x.png\0/../../y", 21)).ok());
}

class PathFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("pmd_paths_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(PathFiles, DatasetFrameOutsideTheDirectoryIsRefused) {
  // The handmade dataset with its first frame pointing at a file next to
  // the dataset directory (which exists, so only containment can refuse).
  const fs::path ds = dir_ / "ds";
  fs::copy(PMD_HANDMADE_DIR, ds, fs::copy_options::recursive);
  std::ofstream(dir_ / "secret.png") << "not for the dataset";
  nlohmann::json j = nlohmann::json::parse(std::ifstream(ds / "dataset.json"));
  j["frames"][0]["file"] = "../secret.png";
  std::ofstream(ds / "dataset.json") << j.dump();
  const auto r = read_dataset(ds);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, (ds / "dataset.json").string() + ": frames[0].file");
  EXPECT_NE(r.error().reason.find("climbs out"), std::string::npos) << r.error().reason;

  // The calibration's dataset hash reads the frames too: refused the same way.
  const auto h = sha256_dataset(ds);
  ASSERT_FALSE(h.ok());
  EXPECT_EQ(h.error().field, (ds / "dataset.json").string() + ": frames[0].file");

  j["frames"][0]["file"] = (dir_ / "secret.png").string();
  std::ofstream(ds / "dataset.json") << j.dump();
  const auto a = read_dataset(ds);
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.error().reason.find("absolute"), std::string::npos) << a.error().reason;
}

TEST_F(PathFiles, DatasetBuiltInCodeIsCheckedWhenLoading) {
  auto ds = read_dataset(PMD_HANDMADE_DIR);
  ASSERT_TRUE(ds.ok()) << ds.error().message();
  ds->frames[2].file = "../../etc/passwd";
  const auto r = load_frames(PMD_HANDMADE_DIR, *ds);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, "frames[2].file");
}

TEST_F(PathFiles, ResultMapOutsideTheDirectoryIsRefused) {
  const nlohmann::json summary{{"format", kResultFormat},
                               {"grid", {{"x0_mm", -1.0}, {"y0_mm", -1.0}, {"dx_mm", 1.0}, {"dy_mm", 1.0}, {"nx", 3}, {"ny", 3}}},
                               {"maps", {{"height", {{"file", "../elsewhere/height.tif"}, {"unit", "um"}}}}}};
  std::ofstream(dir_ / "summary.json") << summary.dump();
  const auto r = read_measurement(dir_);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, (dir_ / "summary.json").string() + ": maps.height.file");
  EXPECT_NE(r.error().reason.find("climbs out"), std::string::npos) << r.error().reason;
}

}  // namespace
}  // namespace pmd
