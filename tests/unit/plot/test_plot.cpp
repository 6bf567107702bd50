#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "pmd-lab/plot_files.hpp"
#include "dataset/files.hpp"
#include "metrology/analysis/curvature.hpp"
#include "metrology/analysis/maps.hpp"
#include "metrology/analysis/stoney.hpp"

namespace pmd {
namespace {

namespace fs = std::filesystem;

// PMD_PLOT_OUT=dir keeps the pictures for a look; otherwise a temp dir.
fs::path out_dir() {
  static const fs::path dir = [] {
    const char* env = std::getenv("PMD_PLOT_OUT");
    fs::path d = env && *env ? fs::path(env) : fs::path(::testing::TempDir()) / ("pmd_plot_" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  return dir;
}

// Removes the temporary output directory (not one given by PMD_PLOT_OUT).
class CleanUp : public ::testing::Environment {
 public:
  void TearDown() override {
    const char* env = std::getenv("PMD_PLOT_OUT");
    if (!(env && *env)) {
      std::error_code ec;
      fs::remove_all(out_dir(), ec);
    }
  }
};
[[maybe_unused]] ::testing::Environment* const kCleanUp = ::testing::AddGlobalTestEnvironment(new CleanUp);

// A bowed 200 mm wafer with a dent, height in mm, NaN outside 196 mm.
Map wafer_height() {
  const Grid g = Grid::centered(200.0, 0.5);
  Map z(g);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      if (std::hypot(x, y) > 98.0) continue;
      z(i, j) = (x * x + 0.7 * y * y) / (2 * 8.0e4) + 2e-3 * std::exp(-((x - 30) * (x - 30) + (y + 20) * (y + 20)) / 200.0);
    }
  return z;
}

cv::Vec3b pixel(const cv::Mat& img, int x, int y) { return img.at<cv::Vec3b>(y, x); }

// True when a temporary of target's writer is left in its directory, under
// whatever suffix the writer gives it ("<name>.tmp-<pid>-<thread>-<n>").
bool temporary_left(const fs::path& target) {
  std::error_code ec;
  const fs::path dir = target.parent_path();
  if (!fs::is_directory(dir, ec)) return false;
  const std::string prefix = target.filename().string() + ".";
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.path().filename().string().rfind(prefix, 0) == 0) return true;
  return false;
}

TEST(Plot, HeatmapIsADecodablePngOfTheExpectedSize) {
  const Map z = wafer_height();
  HeatmapOptions o;
  o.title = "Height (bowed wafer with a dent)";
  o.unit = "um";
  o.scale = 1000.0;
  o.wafer_diameter_mm = 200.0;
  const fs::path p = out_dir() / "height.png";
  const Status s = write_heatmap_png(z, o, p.string());
  ASSERT_TRUE(s.ok()) << s.error().message();
  const cv::Mat img = cv::imread(p.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  const ImageSize want = heatmap_image_size(z.grid, o);
  EXPECT_EQ(want.width, 900);
  EXPECT_EQ(img.cols, want.width);
  EXPECT_EQ(img.rows, want.height);
  EXPECT_GT(img.rows, 600);
  EXPECT_FALSE(temporary_left(p));
  // The corner of the panel is outside the wafer: no-data grey; the centre is coloured.
  int grey = 0, coloured = 0;
  for (int y = 0; y < img.rows; y += 3)
    for (int x = 0; x < img.cols; x += 3) {
      const cv::Vec3b c = pixel(img, x, y);
      if (c == cv::Vec3b(215, 215, 215)) ++grey;
      if (std::abs(c[0] - c[2]) > 60) ++coloured;
    }
  EXPECT_GT(grey, 1000);
  EXPECT_GT(coloured, 10000);
}

TEST(Plot, CurvatureAndStressHeatmapsAndProfiles) {
  const Map z = wafer_height();
  // Slopes of the height by central differences, then curvature and stress.
  Map sx(z.grid), sy(z.grid);
  for (int j = 1; j + 1 < z.grid.ny; ++j)
    for (int i = 1; i + 1 < z.grid.nx; ++i) {
      sx(i, j) = (z(i + 1, j) - z(i - 1, j)) / (2 * z.grid.dx_mm);
      sy(i, j) = (z(i, j + 1) - z(i, j - 1)) / (2 * z.grid.dy_mm);
    }
  auto post = curvature_from_slopes(sx, sy, {});
  ASSERT_TRUE(post.ok());
  CurvatureMaps pre;
  for (Map* m : {&pre.kx, &pre.ky, &pre.mean}) *m = Map(z.grid, 0.0);
  auto st = stoney_stress(pre, *post, {180.5e9, 0.725, 620e-6});
  ASSERT_TRUE(st.ok());

  HeatmapOptions c{.title = "Mean curvature H", .unit = "1/m", .scale = 1000.0, .wafer_diameter_mm = 200.0};
  ASSERT_TRUE(write_heatmap_png(post->mean, c, (out_dir() / "mean_curvature.png").string()).ok());
  HeatmapOptions t{.title = "Twist", .unit = "1/m", .scale = 1000.0, .wafer_diameter_mm = 200.0, .symmetric = true};
  ASSERT_TRUE(write_heatmap_png(post->twist, t, (out_dir() / "twist.png").string()).ok());
  HeatmapOptions so{.title = "Film stress sigma_x (Stoney, Si(100) 725 um, 620 nm)",
                    .unit = "MPa",
                    .scale = 1e-6,
                    .wafer_diameter_mm = 200.0,
                    .colormap = Colormap::kViridis};
  const fs::path sp = out_dir() / "stress_x.png";
  ASSERT_TRUE(write_heatmap_png(st->sigma_x, so, sp.string()).ok());
  EXPECT_FALSE(cv::imread(sp.string()).empty());

  auto sum = summarize_stress(*st);
  ASSERT_TRUE(sum.ok());
  Profile flx;  // a sparse "reference instrument" 3 % low
  for (std::size_t k = 0; k < sum->profile_x_mpa.size(); k += 20)
    flx.emplace_back(sum->profile_x_mpa[k].first, 0.97 * sum->profile_x_mpa[k].second);
  ProfilePlotOptions po{.title = "sigma_x along the horizontal midline (y = 0)",
                        .x_label = "x (mm)",
                        .y_label = "sigma_x (MPa)"};
  const fs::path pp = out_dir() / "profile_x.png";
  const Status ps = write_profile_png({{"PMD", sum->profile_x_mpa, false}, {"FLX (reference)", flx, true}}, po, pp.string());
  ASSERT_TRUE(ps.ok()) << ps.error().message();
  const cv::Mat img = cv::imread(pp.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 900);
  EXPECT_EQ(img.rows, 520);
}

TEST(Plot, RobustRangeIgnoresASpike) {
  Map z = wafer_height();
  z(200, 200) = 5.0;  // a 5 mm spike would wash out a min..max colour range
  HeatmapOptions o{.title = "Height with one spike, 0.5 % robust range", .unit = "um", .scale = 1000.0,
                   .wafer_diameter_mm = 200.0, .robust_percent = 0.5};
  const fs::path p = out_dir() / "height_robust.png";
  ASSERT_TRUE(write_heatmap_png(z, o, p.string()).ok());
  const fs::path q = out_dir() / "height_spike.png";
  o.robust_percent = 0.0;
  o.title = "Height with one spike, min..max range";
  ASSERT_TRUE(write_heatmap_png(z, o, q.string()).ok());
  // With the plain range, almost the whole wafer sits in the bottom colour;
  // with the robust one the colours spread: count distinct panel colours.
  const auto distinct = [](const fs::path& f) {
    const cv::Mat img = cv::imread(f.string());
    std::set<int> seen;
    for (int y = 120; y < 700; y += 2)
      for (int x = 110; x < 720; x += 2) {
        const cv::Vec3b c = img.at<cv::Vec3b>(y, x);
        seen.insert((c[0] << 16) | (c[1] << 8) | c[2]);
      }
    return seen.size();
  };
  EXPECT_GT(distinct(p), 3 * distinct(q));
}

TEST(Plot, CameraImageHeatmap) {
  Image<float> u(640, 480);
  for (int y = 0; y < u.height; ++y)
    for (int x = 0; x < u.width; ++x) {
      const double r = std::hypot(x - 320.0, y - 240.0);
      u(x, y) = r < 200 ? static_cast<float>(1000.0 + 2.5 * x + 0.3 * y) : NAN;
    }
  HeatmapOptions o{.title = "Decoded screen coordinate u", .unit = "px"};
  const fs::path p = out_dir() / "camera_u.png";
  ASSERT_TRUE(write_image_heatmap_png(u, o, p.string()).ok());
  const cv::Mat img = cv::imread(p.string());
  const ImageSize want = heatmap_image_size(640, 480, o);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, want.width);
  EXPECT_EQ(img.rows, want.height);
  EXPECT_LT(img.rows, heatmap_image_size(Grid::centered(200.0, 0.5), o).height);  // 4:3 is flatter than square
}

TEST(Plot, UnwritablePathIsAnErrorNamingItAndLeavesNoFile) {
  const Map z = wafer_height();
  const std::string missing_dir = (out_dir() / "no_such_dir" / "h.png").string();
  Status s = write_heatmap_png(z, {.title = "x"}, missing_dir);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kIo);
  EXPECT_EQ(s.error().field, missing_dir);
  EXPECT_NE(s.error().message().find(missing_dir), std::string::npos);
  EXPECT_FALSE(fs::exists(missing_dir));
  EXPECT_FALSE(temporary_left(missing_dir));

  // The temporary can be written but not renamed over a directory: the
  // temporary must be gone afterwards.
  const fs::path dir_target = out_dir() / "is_a_dir.png";
  fs::create_directories(dir_target);
  s = write_profile_png({{"a", {{0, 1}, {1, 2}}, false}}, {.title = "t"}, dir_target.string());
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, dir_target.string());
  EXPECT_FALSE(temporary_left(dir_target));
  EXPECT_TRUE(fs::is_directory(dir_target));

  // A read-only directory: tests/unit/dataset/test_files.cpp (as an
  // unprivileged child process, so that it also fails when run as root).
}

TEST(Plot, ReplacesAnExistingFileWhole) {
  const fs::path p = out_dir() / "replace.png";
  const std::vector<unsigned char> three{1, 2, 3};
  ASSERT_TRUE(write_file_atomic(p, three).ok());
  EXPECT_EQ(fs::file_size(p), 3u);
  ASSERT_TRUE(write_heatmap_png(wafer_height(), {.title = "again"}, p.string()).ok());
  EXPECT_FALSE(cv::imread(p.string()).empty());
}

TEST(Plot, RejectsBadOptions) {
  const Map z = wafer_height();
  const std::string p = (out_dir() / "bad.png").string();
  Status s = write_heatmap_png(Map{}, {}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "map");
  s = write_heatmap_png(z, {.width_px = 10}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "width_px");
  s = write_heatmap_png(z, {.vmin = 2.0, .vmax = 1.0}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "vmin");
  s = write_heatmap_png(z, {.robust_percent = 50.0}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "robust_percent");
  s = write_heatmap_png(z, {.scale = 0.0}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "scale");
  s = write_profile_png({}, {}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "series");
  s = write_profile_png({{"nan", {{NAN, 1.0}}, false}}, {}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "series");
  s = write_profile_png({{"a", {{0, 1}, {1, 2}}, false}}, {.height_px = 50}, p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "height_px");
  EXPECT_FALSE(fs::exists(p));
  // All-NaN map still renders (grey, "no valid data").
  EXPECT_TRUE(write_heatmap_png(Map(z.grid), {.title = "empty"}, (out_dir() / "empty.png").string()).ok());
}

}  // namespace
}  // namespace pmd
