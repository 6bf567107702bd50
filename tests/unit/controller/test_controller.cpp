// The controller through its in-process API on the simulated tool: pre and
// post of a 200 mm and a 300 mm wafer with the stress of their ids as the
// truth, results stored and read back, judgements, and the bad inputs a
// daemon must survive (wafer ids, a post without a pre, busy, an interlock that opens
// mid-run, a camera that vanishes, an abort), each leaving the hardware
// safe and the daemon serving.
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <functional>
#include <ctime>
#include <fstream>
#include <thread>
#include <csignal>
#include <set>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "metrology/analysis/maps.hpp"
#include "calibration_sample.hpp"
#include "controller/controller.hpp"
#include "hal/sim/sim_wafer.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/dataset.hpp"
#include "dataset/images.hpp"
#include "dataset/result.hpp"
#include "hal/sim/backend.hpp"
#include "hal/sim/world.hpp"
#include "json/json_fields.hpp"
#include "metrology/calibration/observations.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "must.hpp"
#include "sim/mirror.hpp"
#include "sim/surface.hpp"

namespace pmd::controller {
namespace {

using hal::sim::parse_sim_wafer_id;
using hal::sim::sim_film_stress_mpa;
using hal::sim::SimFilm;
using hal::sim::SimWafer;

using nlohmann::json;
using namespace std::chrono_literals;
using test::must;
namespace fs = std::filesystem;

// Returns once a measurement reports more than `percent` progress (or
// after 200 s without it: the test's own assertions then fail).
// Waits (at most 200 s) for a progress event `accept` takes; false if none came.
template <class Accept>
bool wait_for_progress_event(Subscription& events, Accept accept) {
  for (int i = 0; i < 2000; ++i) {
    auto e = events.next(100ms);
    if (e && e->type == Event::Type::kProgress && accept(*e)) return true;
  }
  return false;
}

void wait_for_progress(Subscription& events, double percent) {
  (void)wait_for_progress_event(events, [&](const Event& e) { return e.progress_percent > percent; });
}

class SimToolController : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("pmd_controller_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    ControllerConfig c;
    c.state_dir = dir_;
    c.hardware = default_sim_hardware();
    c.hardware["sim"]["vblank_hz"] = 240;  // quicker flips; the sequence is the same
    c.frame_timeout = 10000ms;
    controller_ = must(Controller::create(c), "create");
  }
  void TearDown() override {
    // Every state change the test made is one of the state table's.
    EXPECT_EQ(controller_->unexpected_transitions(), 0u);
    controller_.reset();
    fs::remove_all(dir_);
  }

  MeasurementRecord measure(const std::string& wafer, MeasurementKind kind, const std::string& recipe = "") {
    StartRequest r;
    r.wafer_id = wafer;
    r.lot = "LOT7";
    r.slot = 3;
    r.kind = kind;
    r.recipe = recipe;
    const StartOutcome s = controller_->start(r);
    if (!s.ok()) throw std::runtime_error("start: " + s.error->message());
    return must(controller_->wait(s.id, 300000ms), "wait");
  }

  std::shared_ptr<hal::sim::World> world() { return hal::sim::world_of(controller_->devices()); }

  fs::path dir_;
  std::unique_ptr<Controller> controller_;
};

TEST_F(SimToolController, PreAndPostGiveTheFilmStressOfTheirIds) {
  for (const char* id : {"sim-300-200", "sim-200--150"}) {
    SCOPED_TRACE(id);
    const double truth = std::string(id) == "sim-300-200" ? 200.0 : -150.0;
    const MeasurementRecord pre = measure(id, MeasurementKind::kPre);
    ASSERT_EQ(pre.state, RecordState::kDone) << pre.error_message;
    EXPECT_FALSE(pre.stress_mean_mpa);  // a pre has no stress
    const MeasurementRecord post = measure(id, MeasurementKind::kPost);
    ASSERT_EQ(post.state, RecordState::kDone) << post.error_message;
    ASSERT_TRUE(post.pre_id);
    EXPECT_EQ(*post.pre_id, pre.id);
    // The reconstruction issue's tolerance: centre values within 1 %.
    ASSERT_TRUE(post.stress_x_center_mpa && post.stress_y_center_mpa && post.stress_mean_mpa);
    EXPECT_NEAR(*post.stress_x_center_mpa, truth, 0.01 * std::abs(truth));
    EXPECT_NEAR(*post.stress_y_center_mpa, truth, 0.01 * std::abs(truth));
    EXPECT_NEAR(*post.stress_mean_mpa, truth, 0.01 * std::abs(truth));
    EXPECT_EQ(post.judgement, Judgement::kNone);  // the built-in recipe has no limits
    // Stored and read back: the index holds exactly the numbers of the files.
    const json summary = must(jf::read_json_file(controller_->store().result_dir(post.id) / "stress" / "summary.json"), "summary");
    EXPECT_EQ(summary["metrics"]["stress_mean_mpa"].get<double>(), *post.stress_mean_mpa);
    EXPECT_EQ(summary["metrics"]["stress_x_center_mpa"].get<double>(), *post.stress_x_center_mpa);
    const json shape = must(jf::read_json_file(controller_->store().result_dir(post.id) / "summary.json"), "shape summary");
    EXPECT_EQ(shape["metrics"]["bow_um"].get<double>(), *post.bow_um);
    EXPECT_EQ(shape["measurement"]["wafer_id"], id);
    EXPECT_EQ(shape["measurement"]["recipe_version"], post.recipe_version);
  }
  EXPECT_EQ(controller_->status().results, 4u);
}

// A status that counts a result never still says processing: the PLC
// server reads its DONE bit and its state register from one status.
TEST_F(SimToolController, AStatusThatCountsTheResultHasLeftProcessing) {
  std::atomic<bool> stop{false};
  std::atomic<int> torn{0}, seen{0};
  std::thread poller([&] {
    while (!stop) {
      const ToolStatus st = controller_->status();
      if (st.results > 0) {
        ++seen;
        if (st.state == State::kProcessing) ++torn;
      }
    }
  });
  const MeasurementRecord m = measure("sim-300-200", MeasurementKind::kPre);
  std::this_thread::sleep_for(50ms);
  stop = true;
  poller.join();
  ASSERT_EQ(m.state, RecordState::kDone) << m.error_message;
  EXPECT_GT(seen.load(), 0);
  EXPECT_EQ(torn.load(), 0);
}

TEST_F(SimToolController, LimitsJudgeAMeasurement) {
  Recipe r = default_sim_recipe(300);
  r.name = "bow-limit";
  r.bow_um = Limit{std::nullopt, 0.001};  // a bowed wafer fails
  must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put");
  const MeasurementRecord m = measure("sim-300-100", MeasurementKind::kSingle, "bow-limit");
  ASSERT_EQ(m.state, RecordState::kDone) << m.error_message;
  EXPECT_EQ(m.judgement, Judgement::kFail);
  r.name = "bow-loose";
  r.bow_um = Limit{-1e4, 1e4};
  must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put");
  EXPECT_EQ(measure("sim-300-100", MeasurementKind::kSingle, "bow-loose").judgement, Judgement::kPass);
}

// The map metrics of docs/accuracy.md over r <= r_max: per-node RMS of (map -
// truth), the spread of the column means (along = 0: means over y, one per
// x) or of the row means (along = 1), and the mean.
struct MapErrors {
  double rms = 0, line_mean_scatter = 0, mean = 0;
};
MapErrors map_errors(const Map& m, double truth, double r_max, int along) {
  double s2 = 0, s1 = 0;
  std::size_t n = 0;
  const int lines = along == 0 ? m.grid.nx : m.grid.ny, len = along == 0 ? m.grid.ny : m.grid.nx;
  std::vector<double> means;
  for (int l = 0; l < lines; ++l) {
    double ls = 0;
    int ln = 0;
    for (int k = 0; k < len; ++k) {
      const int i = along == 0 ? l : k, j = along == 0 ? k : l;
      if (std::hypot(m.grid.x(i), m.grid.y(j)) > r_max || !m.valid(i, j)) continue;
      const double e = m(i, j) - truth;
      s2 += e * e;
      s1 += e;
      ++n;
      ls += e;
      ++ln;
    }
    if (ln >= 20) means.push_back(ls / ln);
  }
  MapErrors out;
  out.rms = std::sqrt(s2 / static_cast<double>(n));
  out.mean = s1 / static_cast<double>(n) + truth;
  double mm = 0;
  for (double v : means) mm += v / static_cast<double>(means.size());
  double v2 = 0;
  for (double v : means) v2 += (v - mm) * (v - mm) / static_cast<double>(means.size());
  out.line_mean_scatter = std::sqrt(v2);
  return out;
}

// The demo's stress maps (pmdd on the simulated tool, sim-300-200,
// the built-in recipe at its default resolution) on a uniform 200 MPa film:
// per-node RMS <= 1 MPa over r <= R - 10 mm, column means of sigma_x and
// row means of sigma_y scattering <= 0.3 MPa (no stripes), the mean within
// 0.1 %. At 7f93fde: 5.5 and 4.8 MPa RMS, scatter 4.4 and 1.06 MPa.
TEST_F(SimToolController, TheStressMapsOfAUniformFilmHaveNoStripesAndMeetTheNoiseTarget) {
  ASSERT_EQ(measure("sim-300-200", MeasurementKind::kPre).state, RecordState::kDone);
  const MeasurementRecord post = measure("sim-300-200", MeasurementKind::kPost);
  ASSERT_EQ(post.state, RecordState::kDone) << post.error_message;
  const fs::path dir = controller_->store().result_dir(post.id) / "stress";
  const json summary = must(jf::read_json_file(dir / "summary.json"), "stress summary");
  const Grid grid = must(grid_from_json(summary["grid"], "grid"), "grid");
  const Map sx = must(read_map_tiff(dir / "stress_x.tif", grid), "stress_x");
  const Map sy = must(read_map_tiff(dir / "stress_y.tif", grid), "stress_y");
  const MapErrors ex = map_errors(sx, 200.0, 140.0, 0), ey = map_errors(sy, 200.0, 140.0, 1);
  std::printf("stress_x: RMS %.3f MPa, column-mean scatter %.3f MPa, mean %.3f MPa\n", ex.rms, ex.line_mean_scatter, ex.mean);
  std::printf("stress_y: RMS %.3f MPa, row-mean scatter %.3f MPa, mean %.3f MPa\n", ey.rms, ey.line_mean_scatter, ey.mean);
  EXPECT_LE(ex.rms, 1.0);
  EXPECT_LE(ey.rms, 1.0);
  EXPECT_LE(ex.line_mean_scatter, 0.3);
  EXPECT_LE(ey.line_mean_scatter, 0.3);
  EXPECT_NEAR(*post.stress_mean_mpa, 200.0, 0.2);
  EXPECT_NEAR(ex.mean, 200.0, 0.2);
  EXPECT_NEAR(ey.mean, 200.0, 0.2);
  // The uncertainty maps (item 3): listed with their unit, their medians in
  // the summary, a post's including its pre's.
  for (const char* name : {"stress_x_sigma", "stress_y_sigma", "stress_mean_sigma"}) {
    ASSERT_TRUE(summary["maps"].contains(name)) << name;
    EXPECT_EQ(summary["maps"][name]["unit"], "MPa");
    const Map m = must(read_map_tiff(dir / summary["maps"][name]["file"].get<std::string>(), grid), name);
    const double median = summary["uncertainty"]["median"][name].get<double>();
    EXPECT_GT(median, 0.0) << name;
    EXPECT_NEAR(map_median(m), median, 1e-6 * median) << name;
  }
  const json top = must(jf::read_json_file(controller_->store().result_dir(post.id) / "summary.json"), "summary");
  for (const char* name : {"height_sigma", "slope_x_sigma", "slope_y_sigma", "curvature_x_sigma", "curvature_y_sigma", "mean_curvature_sigma"}) {
    ASSERT_TRUE(top["maps"].contains(name)) << name;
    EXPECT_GT(top["uncertainty"]["median"][name].get<double>(), 0.0) << name;
  }
  std::printf("median sigma: stress_x %.3g MPa, height %.3g um\n", summary["uncertainty"]["median"]["stress_x_sigma"].get<double>(),
              top["uncertainty"]["median"]["height_sigma"].get<double>());
}

// The non-local stress model on the simulated tool: a
// uniform film measured with analysis.stress_model "nonlocal" gives the
// same 200 MPa as Stoney (the model's rim values come from the measured
// curvature near the edge), and its maps are listed.
TEST_F(SimToolController, TheNonlocalModelOfAUniformFilmIsItsStoneyStress) {
  Recipe r = default_sim_recipe(300);
  r.name = "nonlocal-300";
  r.stress_model = "nonlocal";
  must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put");
  ASSERT_EQ(measure("sim-300-200", MeasurementKind::kPre, r.name).state, RecordState::kDone);
  const MeasurementRecord post = measure("sim-300-200", MeasurementKind::kPost, r.name);
  ASSERT_EQ(post.state, RecordState::kDone) << post.error_message;
  const fs::path dir = controller_->store().result_dir(post.id) / "stress";
  const json summary = must(jf::read_json_file(dir / "summary.json"), "stress summary");
  EXPECT_EQ(summary["stress_model"], "nonlocal");
  for (const char* name : {"stress_nonlocal", "interfacial_shear_x", "interfacial_shear_y"}) EXPECT_TRUE(summary["maps"].contains(name)) << name;
  const Grid grid = must(grid_from_json(summary["grid"], "grid"), "grid");
  const Map s = must(read_map_tiff(dir / "stress_nonlocal.tif", grid), "stress_nonlocal");
  const Map st = must(read_map_tiff(dir / "stress_mean.tif", grid), "stress_mean");
  // Node by node against the truth, beside Stoney's own map of the same
  // data: the non-local map carries the same per-node noise of the
  // curvature, and the rim extrapolation must add little to it.
  double ss = 0, ss_stoney = 0, worst = 0, worst_stoney = 0;
  std::size_t n = 0;
  for (int j = 0; j < grid.ny; ++j)
    for (int i = 0; i < grid.nx; ++i)
      if (std::hypot(grid.x(i), grid.y(j)) <= 140 && std::isfinite(s(i, j)) && std::isfinite(st(i, j))) {
        const double e = s(i, j) - 200.0, es = st(i, j) - 200.0;
        ss += e * e;
        ss_stoney += es * es;
        worst = std::max(worst, std::abs(e));
        worst_stoney = std::max(worst_stoney, std::abs(es));
        ++n;
      }
  const double rms = std::sqrt(ss / static_cast<double>(n)), rms_stoney = std::sqrt(ss_stoney / static_cast<double>(n));
  std::printf("non-local: record mean %.3f MPa, centre %.3f MPa; within r <= 140 mm RMS %.3f MPa, largest %.3f MPa "
              "(Stoney's map: RMS %.3f, largest %.3f MPa)\n",
              *post.stress_mean_mpa, *post.stress_x_center_mpa, rms, worst, rms_stoney, worst_stoney);
  EXPECT_NEAR(*post.stress_mean_mpa, 200.0, 0.2);  // 0.1 %, as Stoney's
  EXPECT_NEAR(*post.stress_x_center_mpa, 200.0, 1.0);
  EXPECT_LE(rms, 1.0);  // the stress maps' noise target (docs/accuracy.md)
  // The local term's weight is F / (1 + nu) on Kx + Ky where Stoney's mean
  // map has F / 2: 2 / (1 + nu) = 1.56x the per-node noise for Si(100)
  // (docs/analysis.md "Non-uniform films"); the rim values may add at most
  // a tenth to that.
  EXPECT_LE(rms, 1.1 * 2.0 / (1.0 + 0.28) * rms_stoney);
}

// Non-uniform films on the simulated tool: the post's
// shape is the simulator's plate solver's (sim-300-200-radial: 200 MPa at
// the centre, 300 at the rim; -hotspot: +50 % over a 20 mm spot), rendered
// and measured end to end with analysis.stress_model "nonlocal". Against
// the film's stress over r <= R - 10 mm: the per-node RMS meets the stress
// maps' noise target (1 MPa, as for a uniform film), and no 10 mm ring of
// radius carries a mean error above 0.5 MPa (0.25 %: no structured bias),
// where Stoney's local formula on the same data is wrong by more than 2 %.
// (2 % at every node is the model's test against the plate's exact
// curvature, test_accuracy_nonlocal; here a node's own noise decides its
// largest error.)
struct FilmErrors {
  double rms = 0, worst_rel = 0, worst_ring_mean = 0, rms_stoney = 0, worst_rel_stoney = 0;
};

FilmErrors film_errors(Controller& c, const std::string& wafer_id, const std::string& recipe,
                       const std::function<MeasurementRecord(const std::string&, MeasurementKind, const std::string&)>& measure) {
  FilmErrors out;
  const MeasurementRecord pre = measure(wafer_id, MeasurementKind::kPre, recipe);
  EXPECT_EQ(pre.state, RecordState::kDone) << pre.error_message;
  const MeasurementRecord post = measure(wafer_id, MeasurementKind::kPost, recipe);
  EXPECT_EQ(post.state, RecordState::kDone) << post.error_message;
  if (post.state != RecordState::kDone) return out;
  const fs::path dir = c.store().result_dir(post.id) / "stress";
  const json summary = must(jf::read_json_file(dir / "summary.json"), "stress summary");
  const Grid grid = must(grid_from_json(summary["grid"], "grid"), "grid");
  const Map s = must(read_map_tiff(dir / "stress_nonlocal.tif", grid), "stress_nonlocal");
  const Map st = must(read_map_tiff(dir / "stress_mean.tif", grid), "stress_mean");
  const SimWafer w = *parse_sim_wafer_id(wafer_id);
  const double r_max = 0.5 * w.diameter_mm - 10;
  constexpr int kRings = 15;  // 10 mm each
  double ss = 0, ss_stoney = 0, ring_sum[kRings] = {};
  std::size_t n = 0, ring_n[kRings] = {};
  for (int j = 0; j < grid.ny; ++j)
    for (int i = 0; i < grid.nx; ++i) {
      const double x = grid.x(i), y = grid.y(j), r = std::hypot(x, y);
      if (r > r_max || !std::isfinite(s(i, j)) || !std::isfinite(st(i, j))) continue;
      const double truth = sim_film_stress_mpa(w, x, y), e = s(i, j) - truth, es = st(i, j) - truth;
      ss += e * e;
      ss_stoney += es * es;
      out.worst_rel = std::max(out.worst_rel, std::abs(e) / std::abs(truth));
      out.worst_rel_stoney = std::max(out.worst_rel_stoney, std::abs(es) / std::abs(truth));
      const int k = std::min(kRings - 1, static_cast<int>(r / 10));
      ring_sum[k] += e;
      ++ring_n[k];
      ++n;
    }
  for (int k = 0; k < kRings; ++k)
    if (ring_n[k]) out.worst_ring_mean = std::max(out.worst_ring_mean, std::abs(ring_sum[k] / static_cast<double>(ring_n[k])));
  out.rms = std::sqrt(ss / static_cast<double>(n));
  out.rms_stoney = std::sqrt(ss_stoney / static_cast<double>(n));
  std::printf("%s: non-local RMS %.3f MPa, largest ring mean %.3f MPa, largest node %.2f %%; Stoney RMS %.3f MPa, "
              "largest node %.2f %% (%zu nodes)\n",
              wafer_id.c_str(), out.rms, out.worst_ring_mean, 100 * out.worst_rel, out.rms_stoney, 100 * out.worst_rel_stoney, n);
  return out;
}

TEST_F(SimToolController, NonUniformFilmsRenderedFromThePlateSolverAreMeasuredByTheNonlocalModel) {
  Recipe r = default_sim_recipe(300);
  r.name = "nonlocal-300";
  r.stress_model = "nonlocal";
  must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put");
  auto m = [&](const std::string& id, MeasurementKind k, const std::string& recipe) { return measure(id, k, recipe); };
  for (const char* id : {"sim-300-200-radial", "sim-300-200-hotspot"}) {
    const FilmErrors e = film_errors(*controller_, id, r.name, m);
    EXPECT_LE(e.rms, 1.0) << id;
    EXPECT_LE(e.worst_ring_mean, 0.5) << id;
    EXPECT_GT(e.worst_rel_stoney, 0.02) << id;
  }
}

// Dies: on a patterned wafer with a uniform 200 MPa
// film, every die with enough data has its mean within 1 % of 200 MPa, the
// dies that hold a scattering (dark) square are flagged no_data, and the
// table is in the summary and in stress/dies.csv; the die limits judge.
TEST_F(SimToolController, DiesOfAPatternedWaferGiveTheirStressOrAreFlaggedWithoutData) {
  Recipe r = default_sim_recipe(300);
  r.name = "dies-20";
  r.dies = DieGrid{};
  r.dies->pitch_x_mm = r.dies->pitch_y_mm = 20;
  r.dies->offset_x_mm = 10;  // die centres on x = 90 and y = 0: where the dark squares sit (hal/sim/sim_wafer.cpp)
  r.dies->min_valid_fraction = 0.8;
  r.die_stress_mpa = Limit{190.0, 210.0};
  must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put");
  ASSERT_EQ(measure("sim-300-200-patterned", MeasurementKind::kPre, r.name).state, RecordState::kDone);
  const MeasurementRecord post = measure("sim-300-200-patterned", MeasurementKind::kPost, r.name);
  ASSERT_EQ(post.state, RecordState::kDone) << post.error_message;
  EXPECT_EQ(post.judgement, Judgement::kPass);
  const json summary = must(jf::read_json_file(controller_->store().result_dir(post.id) / "summary.json"), "summary");
  ASSERT_TRUE(summary.contains("dies")) << summary.dump();
  const json& table = summary["dies"]["table"];
  std::size_t with_data = 0, flagged = 0;
  double worst = 0;
  for (const json& d : table) {
    const double x = d["center_mm"][0].get<double>(), y = d["center_mm"][1].get<double>();
    // The eight dark 12 mm squares at r = 90 mm, every 45 degrees: the
    // share of this die's area they cover.
    double dark_mm2 = 0;
    for (int k = 0; k < 8; ++k) {
      const double cx = 90 * std::cos(k * M_PI / 4), cy = 90 * std::sin(k * M_PI / 4);
      const double ox = std::max(0.0, std::min(x + 10, cx + 6) - std::max(x - 10, cx - 6));
      const double oy = std::max(0.0, std::min(y + 10, cy + 6) - std::max(y - 10, cy - 6));
      dark_mm2 += ox * oy;
    }
    // A quarter dark, with the lost ring around the dark (the decode's
    // erosion), leaves less than the 80 % of data the grid asks for.
    const bool dark = dark_mm2 >= 0.25 * 400;
    if (d["verdict"] == "no_data") {
      ++flagged;
      EXPECT_TRUE(d["stress_mean_mpa"].is_null());
      continue;
    }
    EXPECT_FALSE(dark) << "die at " << x << ", " << y << " is a quarter dark and was not flagged: " << d.dump();
    ++with_data;
    worst = std::max(worst, std::abs(d["stress_mean_mpa"].get<double>() - 200.0));
    EXPECT_EQ(d["verdict"], "pass");
  }
  std::printf("%zu dies with data (worst mean %.3f MPa off 200), %zu flagged without data\n", with_data, worst, flagged);
  EXPECT_LE(worst, 2.0);  // 1 %
  EXPECT_GE(flagged, 4u);
  EXPECT_GE(with_data, 100u);
  EXPECT_EQ(summary["dies"]["count"].get<std::size_t>(), table.size());
  EXPECT_EQ(summary["dies"]["no_data"].get<std::size_t>(), flagged);
  std::ifstream csv(controller_->store().result_dir(post.id) / "stress" / "dies.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header, "column,row,x_mm,y_mm,nodes,valid_fraction,stress_mean_mpa,curvature_range_per_m,warp_um,verdict");
  std::size_t lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  EXPECT_EQ(lines, table.size());
  // The die map (the picture: pmdctl fetch --map die_stress --out dies.png):
  // each die with data painted with its mean, the others empty.
  const fs::path sdir = controller_->store().result_dir(post.id) / "stress";
  const json ssum = must(jf::read_json_file(sdir / "summary.json"), "stress summary");
  ASSERT_TRUE(ssum["maps"].contains("die_stress"));
  const Grid grid = must(grid_from_json(ssum["grid"], "grid"), "grid");
  const Map dm = must(read_map_tiff(sdir / "die_stress.tif", grid), "die_stress");
  for (const json& d : table) {
    const double x = d["center_mm"][0].get<double>(), y = d["center_mm"][1].get<double>();
    const int i = static_cast<int>(std::lround((x - grid.x0_mm) / grid.dx_mm)), j = static_cast<int>(std::lround((y - grid.y0_mm) / grid.dy_mm));
    if (d["verdict"] == "no_data")
      EXPECT_TRUE(std::isnan(dm(i, j)));
    else
      EXPECT_NEAR(dm(i, j), d["stress_mean_mpa"].get<double>(), 1e-3);
  }
}

// Quality gates: a result outside its recipe's quality limits
// fails with 306 naming the figure and the limit; nothing of it is stored
// as done; the tool is in error until reset, as for any other fault.
TEST_F(SimToolController, AResultOutsideItsQualityLimitsFailsWithItsFaultAndIsNotStored) {
  const MeasurementRecord good = measure("sim-200-100", MeasurementKind::kSingle);
  ASSERT_EQ(good.state, RecordState::kDone) << good.error_message;
  const json summary = must(jf::read_json_file(controller_->store().result_dir(good.id) / "summary.json"), "summary");
  ASSERT_TRUE(summary.contains("quality")) << summary.dump();
  EXPECT_TRUE(summary["quality"]["passed"].get<bool>());
  EXPECT_EQ(summary["quality"]["limits"]["min_valid_fraction"], QualityLimits{}.min_valid_fraction);
  const double valid = summary["quality"]["figures"]["valid_fraction"].get<double>();
  const double sigma = summary["quality"]["figures"]["screen_sigma_median_px"].get<double>();
  ASSERT_GT(valid, 0.5);
  ASSERT_GT(sigma, 0.0);
  struct Case {
    const char* name;
    const char* figure;
    std::function<void(QualityLimits&)> set;
  };
  const Case cases[] = {
      {"gate-valid", "valid_fraction", [&](QualityLimits& q) { q.min_valid_fraction = std::min(1.0, valid + 0.01); }},
      {"gate-sigma", "screen_sigma_median_px", [&](QualityLimits& q) { q.max_screen_sigma_px = 0.5 * sigma; }},
      {"gate-modulation", "modulation_median", [](QualityLimits& q) { q.min_modulation = 0.99; }},
  };
  MeasurementQuery done_query;
  done_query.state = RecordState::kDone;
  const std::size_t done_before = must(controller_->store().query(done_query), "query").size();
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    Recipe r = default_sim_recipe(200);
    r.name = c.name;
    c.set(r.quality);
    must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put");
    const MeasurementRecord m = measure("sim-200-100", MeasurementKind::kSingle, c.name);
    EXPECT_EQ(m.state, RecordState::kFailed);
    EXPECT_EQ(m.error_code, code(Fault::kQualityGate));
    EXPECT_NE(m.error_message.find(c.figure), std::string::npos) << m.error_message;
    EXPECT_FALSE(m.bow_um);
    EXPECT_FALSE(fs::exists(controller_->store().result_dir(m.id) / "summary.json"));
    EXPECT_EQ(controller_->status().state, State::kError);
    EXPECT_EQ(controller_->status().last_fault, Fault::kQualityGate);
    must(controller_->reset_error(), "reset");
  }
  EXPECT_EQ(must(controller_->store().query(done_query), "query").size(), done_before);
}

// A post forms no stress with a pre that does not pass the post recipe's
// quality limits: refused at the start (before a capture) with 307.
TEST_F(SimToolController, APostRefusesAPreOutsideItsQualityLimits) {
  const MeasurementRecord pre = measure("sim-200-100", MeasurementKind::kPre);
  ASSERT_EQ(pre.state, RecordState::kDone) << pre.error_message;
  Recipe r = default_sim_recipe(200);
  r.name = "post-strict";
  r.quality.min_modulation = 0.99;
  must(controller_->store().put_recipe(r.name, recipe_to_json(r).dump()), "put");
  StartRequest req;
  req.wafer_id = "sim-200-100";
  req.kind = MeasurementKind::kPost;
  req.recipe = r.name;
  const StartOutcome s = controller_->start(req);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error->fault, Fault::kPreQualityFailed);
  EXPECT_NE(s.error->message().find("pre " + std::to_string(pre.id)), std::string::npos) << s.error->message();
  EXPECT_NE(s.error->message().find("min_modulation"), std::string::npos) << s.error->message();
  EXPECT_EQ(controller_->status().state, State::kDone);  // a refusal, not a fault of the tool
  // Nor with a pre of another resolution: a stress is a difference of two
  // curvatures of one estimator.
  Recipe coarse = default_sim_recipe(200);
  coarse.name = "post-coarse";
  coarse.resolution_mm = 5.0;
  must(controller_->store().put_recipe(coarse.name, recipe_to_json(coarse).dump()), "put");
  req.recipe = coarse.name;
  const StartOutcome other = controller_->start(req);
  ASSERT_FALSE(other.ok());
  EXPECT_EQ(other.error->fault, Fault::kRecipeInvalid);
  EXPECT_EQ(other.error->error.field, "recipe.analysis.resolution_mm");
  const MeasurementRecord post = measure("sim-200-100", MeasurementKind::kPost);
  ASSERT_EQ(post.state, RecordState::kDone) << post.error_message;
  EXPECT_EQ(*post.pre_id, pre.id);
}

TEST_F(SimToolController, BadRequestsAreRefusedWithTheirCodes) {
  auto code_of = [&](StartRequest r) {
    const StartOutcome s = controller_->start(r);
    return s.ok() ? Fault::kNone : s.error->fault;
  };
  StartRequest r;
  r.wafer_id = "";
  EXPECT_EQ(code_of(r), Fault::kWaferIdInvalid);
  r.wafer_id = std::string(33, 'W');
  EXPECT_EQ(code_of(r), Fault::kWaferIdInvalid);
  r.wafer_id = "W\x01";
  EXPECT_EQ(code_of(r), Fault::kWaferIdInvalid);
  r.wafer_id = "sim-300-50";
  r.lot = std::string(17, 'L');
  EXPECT_EQ(code_of(r), Fault::kLotOrSlotInvalid);
  r.lot = "";
  r.slot = 300;
  EXPECT_EQ(code_of(r), Fault::kLotOrSlotInvalid);
  r.slot = 1;
  r.kind = MeasurementKind::kPost;
  EXPECT_EQ(code_of(r), Fault::kNoPreMeasurement);
  r.kind = MeasurementKind::kSingle;
  r.recipe = "no-such-recipe";
  EXPECT_EQ(code_of(r), Fault::kRecipeNotFound);
  r.recipe = "";
  r.wafer_id = "W0001";  // not a sim wafer and no recipe
  EXPECT_EQ(code_of(r), Fault::kRecipeNotFound);
  // Busy while one runs.
  r.wafer_id = "sim-300-50";
  const StartOutcome first = controller_->start(r);
  ASSERT_TRUE(first.ok());
  EXPECT_EQ(code_of(r), Fault::kBusy);
  EXPECT_EQ(must(controller_->wait(first.id, 300000ms), "wait").state, RecordState::kDone);
}

TEST_F(SimToolController, DoorOpenedMidRunAbortsSafelyAndTheToolStillServes) {
  auto events = controller_->subscribe(4096);
  StartRequest r;
  r.wafer_id = "sim-300-120";
  const StartOutcome s = controller_->start(r);
  ASSERT_TRUE(s.ok());
  // Open the door once the capture is under way.
  wait_for_progress(*events, 10);
  world()->set_door_closed(false);
  const MeasurementRecord m = must(controller_->wait(s.id, 120000ms), "wait");
  EXPECT_EQ(m.state, RecordState::kFailed);
  EXPECT_EQ(m.error_code, code(Fault::kInterlockOpenedMidRun)) << m.error_message;
  EXPECT_EQ(controller_->status().state, State::kError);
  // Safe: vacuum off, lift pins down.
  EXPECT_FALSE(*world()->output("vacuum"));
  EXPECT_FALSE(*world()->output("lift_pins"));
  // A start while the door is open is refused at the interlock, after a reset.
  must(controller_->reset_error(), "reset");
  const StartOutcome again = controller_->start(r);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(must(controller_->wait(again.id, 120000ms), "wait").error_code, code(Fault::kDoorOpen));
  must(controller_->reset_error(), "reset");
  world()->set_door_closed(true);
  EXPECT_EQ(measure("sim-300-120", MeasurementKind::kSingle).state, RecordState::kDone);
}

TEST_F(SimToolController, CameraThatVanishesMidRunIsCameraLost) {
  auto events = controller_->subscribe(4096);
  StartRequest r;
  r.wafer_id = "sim-300-80";
  const StartOutcome s = controller_->start(r);
  ASSERT_TRUE(s.ok());
  wait_for_progress(*events, 10);
  world()->unplug_camera();
  const MeasurementRecord m = must(controller_->wait(s.id, 120000ms), "wait");
  EXPECT_EQ(m.state, RecordState::kFailed);
  EXPECT_EQ(m.error_code, code(Fault::kCameraLost)) << m.error_message;
  EXPECT_FALSE(*world()->output("vacuum"));
}

// The simulated camera, whose start throws std::bad_alloc once: memory
// that runs out where no Expected carries it (a buffer of the camera's
// driver, a thread that cannot start).
class CameraOutOfMemoryAtStart final : public hal::Camera {
 public:
  explicit CameraOutOfMemoryAtStart(std::unique_ptr<hal::Camera> inner) : inner_(std::move(inner)) {}
  const hal::CameraInfo& info() const override { return inner_->info(); }
  Status configure(const hal::CameraSettings& s) override { return inner_->configure(s); }
  Status start() override {
    if (!thrown_) {
      thrown_ = true;
      throw std::bad_alloc();
    }
    return inner_->start();
  }
  Status stop() override { return inner_->stop(); }
  Expected<hal::Frame> next_frame(std::chrono::milliseconds timeout) override { return inner_->next_frame(timeout); }
  Status software_trigger() override { return inner_->software_trigger(); }
  hal::CameraStats stats() const override { return inner_->stats(); }

 private:
  std::unique_ptr<hal::Camera> inner_;
  bool thrown_ = false;
};

// An exception that escapes the capture is that measurement's fault, not
// pmdd's end: out of memory is 604 (not 605 internal), the hardware is
// made safe, and after a reset the tool measures again.
TEST_F(SimToolController, MemoryThatRunsOutInTheCaptureIs604AndTheToolMeasuresAgain) {
  hal::Devices& d = controller_->devices();
  d.camera = std::make_unique<CameraOutOfMemoryAtStart>(std::move(d.camera));
  StartRequest r;
  r.wafer_id = "sim-300-80";
  const StartOutcome s = controller_->start(r);
  ASSERT_TRUE(s.ok()) << s.error->message();
  const MeasurementRecord m = must(controller_->wait(s.id, 120000ms), "wait");
  EXPECT_EQ(m.state, RecordState::kFailed);
  EXPECT_EQ(m.error_code, code(Fault::kOutOfMemory)) << m.error_message;
  EXPECT_NE(m.error_message.find("out of memory"), std::string::npos) << m.error_message;
  EXPECT_FALSE(*world()->output("vacuum"));
  if (controller_->status().state == State::kError) must(controller_->reset_error(), "reset");
  EXPECT_EQ(measure("sim-300-80", MeasurementKind::kSingle).state, RecordState::kDone);
}

TEST_F(SimToolController, AbortLeavesTheToolReady) {
  auto events = controller_->subscribe(4096);
  StartRequest r;
  r.wafer_id = "sim-300-80";
  const StartOutcome s = controller_->start(r);
  ASSERT_TRUE(s.ok());
  wait_for_progress(*events, 5);
  must(controller_->abort(), "abort");
  const MeasurementRecord m = must(controller_->wait(s.id, 120000ms), "wait");
  EXPECT_EQ(m.state, RecordState::kAborted);
  EXPECT_EQ(m.error_code, code(Fault::kAbortedByOperator));
  EXPECT_EQ(controller_->status().state, State::kReady);
  EXPECT_FALSE(*world()->output("vacuum"));
}

// An abort while the wafer is being reconstructed stops it at the next RC
// round (cancellation at the natural checkpoints), not
// after the last: the measurement is aborted (601) with the round named,
// nothing of it is stored, and the tool measures again.
TEST_F(SimToolController, AbortDuringTheReconstructionStopsAtTheNextRound) {
  auto events = controller_->subscribe(4096);
  StartRequest r;
  r.wafer_id = "sim-300-80";
  const StartOutcome s = controller_->start(r);
  ASSERT_TRUE(s.ok());
  ASSERT_TRUE(wait_for_progress_event(*events, [](const Event& e) { return e.step.rfind("reconstruct, round 1/", 0) == 0; }))
      << "no progress event of the first RC round";
  must(controller_->abort(), "abort");
  const MeasurementRecord m = must(controller_->wait(s.id, 120000ms), "wait");
  EXPECT_EQ(m.state, RecordState::kAborted);
  EXPECT_EQ(m.error_code, code(Fault::kAbortedByOperator));
  EXPECT_NE(m.error_message.find("stopped on request after round"), std::string::npos) << m.error_message;
  EXPECT_FALSE(fs::exists(controller_->store().result_dir(s.id) / "summary.json"));
  EXPECT_EQ(controller_->status().state, State::kReady);
  const MeasurementRecord again = measure("sim-300-80", MeasurementKind::kSingle);
  EXPECT_EQ(again.state, RecordState::kDone) << again.error_message;
}

std::string file_bytes(const fs::path& p) { return must(pmd::read_text(p), p.string()); }

std::size_t files_in(const fs::path& dir) {
  std::error_code ec;
  std::size_t n = 0;
  for (const auto& e : fs::directory_iterator(dir, ec)) n += e.is_regular_file(ec) ? 1 : 0;
  return n;
}

// Kept raw frames (the capture never holds a wafer's
// frames): each is written to the measurement's spool as it comes, by the
// decoding thread, and linked into the result; the spool goes with the
// measurement, whether it is aborted or done.
TEST_F(SimToolController, KeptFramesAreWrittenAsTheyComeAndTheSpoolGoesWithTheMeasurement) {
  Recipe keep = default_sim_recipe(200);
  keep.name = "keep-200";
  keep.keep_raw_frames = true;
  must(controller_->store().put_recipe(keep.name, recipe_to_json(keep).dump()), "put");
  auto events = controller_->subscribe(4096);
  StartRequest r;
  r.wafer_id = "sim-200-100";
  r.recipe = keep.name;
  const StartOutcome s = controller_->start(r);
  ASSERT_TRUE(s.ok());
  const fs::path spool = controller_->store().spool_dir(s.id);
  // Half the patterns shown (capture progress is 0..80 %).
  ASSERT_TRUE(wait_for_progress_event(*events, [&](const Event& e) { return e.measurement_id == s.id && e.progress_percent >= 40; }));
  const std::size_t spooled = files_in(spool);
  std::printf("at half the capture: %zu of 48 frames in the spool\n", spooled);
  EXPECT_GE(spooled, 1u) << "frames are written while the capture runs";
  EXPECT_LT(spooled, 48u);
  must(controller_->abort(), "abort");
  const MeasurementRecord aborted = must(controller_->wait(s.id, 120000ms), "wait");
  EXPECT_EQ(aborted.state, RecordState::kAborted);
  EXPECT_FALSE(fs::exists(spool)) << "an aborted measurement leaves no spool";

  const MeasurementRecord done = measure("sim-200-100", MeasurementKind::kSingle, keep.name);
  ASSERT_EQ(done.state, RecordState::kDone) << done.error_message;
  EXPECT_FALSE(fs::exists(controller_->store().spool_dir(done.id)));
  const fs::path dir = controller_->store().result_dir(done.id);
  EXPECT_EQ(files_in(dir / "frames"), 48u);
  const Dataset ds = must(read_dataset(dir), "dataset.json");
  ASSERT_EQ(ds.frames.size(), 48u);
  // The stored frames decode to what the measurement decoded: the same
  // valid pixel count as its summary.
  const json summary = must(jf::read_json_file(dir / "summary.json"), "summary");
  // (A recipe sets no decode options: pmdd decodes with the defaults.)
  const DecodeResult d = must(decode_dataset_frames(dir, ds, DecodeOptions{}), "decode");
  EXPECT_EQ(static_cast<std::int64_t>(d.stats.valid), summary["decode"]["valid"].get<std::int64_t>());

  // Reprocessing it reads the frames one at a time, each a checkpoint: an
  // abort at the first stops the decode there (aborted, 601, the frame
  // named), and nothing of it is stored.
  ReprocessRequest again;
  again.id = done.id;
  const StartOutcome rs = controller_->reprocess(again);
  ASSERT_TRUE(rs.ok());
  ASSERT_TRUE(wait_for_progress_event(*events, [&](const Event& e) {
    return e.measurement_id == rs.id && e.step.rfind("load and decode frames 1/", 0) == 0;
  }));
  must(controller_->abort(), "abort");
  const MeasurementRecord stopped = must(controller_->wait(rs.id, 120000ms), "wait");
  EXPECT_EQ(stopped.state, RecordState::kAborted);
  EXPECT_EQ(stopped.error_code, code(Fault::kAbortedByOperator));
  EXPECT_NE(stopped.error_message.find("stopped on request after frame"), std::string::npos) << stopped.error_message;
  EXPECT_FALSE(fs::exists(controller_->store().result_dir(rs.id) / "summary.json"));
  EXPECT_EQ(controller_->status().state, State::kReady);
}

// Frames replayed from files (hardware.sim.replay): a measurement that
// kept its frames, replayed by a tool that renders nothing, gives the very
// same maps. This is how the product's own memory is measured without the
// simulator's (docs/performance.md "Memory"). A replay directory without
// frames is refused by its field.
TEST_F(SimToolController, FramesReplayedFromFilesGiveTheMapsOfTheMeasurementThatKeptThem) {
  Recipe keep = default_sim_recipe(200);
  keep.name = "keep-200";
  keep.keep_raw_frames = true;
  must(controller_->store().put_recipe(keep.name, recipe_to_json(keep).dump()), "put");
  const MeasurementRecord kept = measure("sim-200-100", MeasurementKind::kSingle, keep.name);
  ASSERT_EQ(kept.state, RecordState::kDone) << kept.error_message;
  const fs::path src = controller_->store().result_dir(kept.id);

  const fs::path replay_dir = dir_ / "replaying";
  ControllerConfig c;
  c.state_dir = replay_dir;
  c.hardware = default_sim_hardware();
  c.hardware["sim"]["replay"] = json::array({(src / "frames").string()});
  auto replaying = must(Controller::create(c), "create with replay");
  EXPECT_EQ(hal::sim::world_of(replaying->devices())->expose().renderer, nullptr) << "nothing is traced when frames are replayed";
  StartRequest r;
  r.wafer_id = "sim-200-100";
  r.kind = MeasurementKind::kSingle;
  const StartOutcome s = replaying->start(r);
  ASSERT_TRUE(s.ok()) << s.error->message();
  const MeasurementRecord again = must(replaying->wait(s.id, 300000ms), "wait");
  ASSERT_EQ(again.state, RecordState::kDone) << again.error_message;
  EXPECT_EQ(again.bow_um, kept.bow_um);
  for (const char* map : {"height.tif", "slope_x.tif", "slope_y.tif", "curvature_x.tif", "height_sigma.tif"})
    EXPECT_EQ(must(read_text(replaying->store().result_dir(again.id) / map), map), must(read_text(src / map), map)) << map;
  replaying.reset();

  for (const json& bad : {json::array(), json::array({(dir_ / "no-such-dir").string()}), json::array({1})}) {
    ControllerConfig b = c;
    b.state_dir = dir_ / "bad";
    b.hardware["sim"]["replay"] = bad;
    auto refused = Controller::create(b);
    ASSERT_FALSE(refused.ok()) << bad.dump();
    EXPECT_NE(refused.error().field.find("sim.replay"), std::string::npos) << refused.error().message();
  }
}

// Reprocessing: a post whose recipe kept its raw frames,
// processed again with the same recipe version, gives the very same files;
// with another version, the same maps judged by its limits and its edge
// exclusion; a grid its pre does not share fails that measurement. The
// frames are the source's (hard links), stored as a dataset that pmd-lab
// can read. Bad requests are refused with their codes, and a reprocessing
// that fails is its measurement's failure, not the tool's.
TEST_F(SimToolController, ReprocessingStoredFramesGivesTheSameMapsOrThoseOfAnotherRecipe) {
  Recipe keep = default_sim_recipe(200);
  keep.name = "keep-200";
  keep.keep_raw_frames = true;
  const int v1 = must(controller_->store().put_recipe(keep.name, recipe_to_json(keep).dump()), "put v1");
  const MeasurementRecord pre = measure("sim-200-100", MeasurementKind::kPre);  // no frames kept
  ASSERT_EQ(pre.state, RecordState::kDone) << pre.error_message;
  const MeasurementRecord post = measure("sim-200-100", MeasurementKind::kPost, keep.name);
  ASSERT_EQ(post.state, RecordState::kDone) << post.error_message;
  const fs::path src = controller_->store().result_dir(post.id);
  ASSERT_TRUE(fs::exists(src / "dataset.json"));

  auto reprocess = [&](ReprocessRequest r) {
    const StartOutcome s = controller_->reprocess(r);
    if (!s.ok()) throw std::runtime_error("reprocess: " + s.error->message());
    return must(controller_->wait(s.id, 300000ms), "wait");
  };
  ReprocessRequest same;
  same.id = post.id;
  const MeasurementRecord again = reprocess(same);
  ASSERT_EQ(again.state, RecordState::kDone) << again.error_message;
  EXPECT_EQ(again.reprocessed_from, post.id);
  EXPECT_EQ(again.pre_id, post.pre_id);
  EXPECT_EQ(again.kind, MeasurementKind::kPost);
  EXPECT_EQ(again.wafer_id, post.wafer_id);
  EXPECT_EQ(again.recipe_version, v1);
  EXPECT_EQ(again.calibration_id, post.calibration_id);
  EXPECT_EQ(again.stress_mean_mpa, post.stress_mean_mpa);
  EXPECT_EQ(again.bow_um, post.bow_um);
  const fs::path dst = controller_->store().result_dir(again.id);
  for (const char* f : {"height.tif", "slope_x.tif", "mean_curvature.tif", "stress/stress_mean.tif", "dataset.json"})
    EXPECT_EQ(file_bytes(dst / f), file_bytes(src / f)) << f;
  struct stat a {}, b {};
  ASSERT_EQ(::stat((src / "frames" / "frame_000.png").c_str(), &a), 0);
  ASSERT_EQ(::stat((dst / "frames" / "frame_000.png").c_str(), &b), 0);
  EXPECT_EQ(a.st_ino, b.st_ino) << "the frames are the source's, linked";

  // Another version: a wider edge exclusion and a stress limit the film
  // exceeds. Same maps and stress, bow and warp of the new exclusion, and
  // the judgement of the new limit.
  Recipe judged = keep;
  judged.edge_exclusion_mm = 10;
  judged.stress_mpa = Limit{std::nullopt, 50.0};
  const int v2 = must(controller_->store().put_recipe(keep.name, recipe_to_json(judged).dump()), "put v2");
  ASSERT_EQ(v2, v1 + 1);
  const MeasurementRecord other = reprocess(same);  // the latest version of the name
  ASSERT_EQ(other.state, RecordState::kDone) << other.error_message;
  EXPECT_EQ(other.recipe_version, v2);
  EXPECT_EQ(other.judgement, Judgement::kFail);
  EXPECT_EQ(post.judgement, Judgement::kNone);
  EXPECT_EQ(other.stress_mean_mpa, post.stress_mean_mpa);
  EXPECT_NE(other.warp_um, post.warp_um);
  const json summary = must(jf::read_json_file(controller_->store().result_dir(other.id) / "summary.json"), "summary");
  EXPECT_EQ(summary["options"]["edge_exclusion_mm"].get<double>(), 10.0);
  EXPECT_EQ(summary["measurement"]["reprocessed_from"].get<std::int64_t>(), post.id);
  EXPECT_EQ(file_bytes(controller_->store().result_dir(other.id) / "height.tif"), file_bytes(src / "height.tif"));
  // A grid other than its pre's: the post's stress cannot be formed, said
  // as that measurement's failure; the tool stays ready.
  Recipe coarse = keep;
  coarse.grid_mm = 1.0;
  ASSERT_EQ(must(controller_->store().put_recipe(keep.name, recipe_to_json(coarse).dump()), "put v3"), v2 + 1);
  const MeasurementRecord mismatch = reprocess(same);
  EXPECT_EQ(mismatch.state, RecordState::kFailed);
  EXPECT_EQ(mismatch.error_code, code(Fault::kReconstructionFailed));
  EXPECT_NE(mismatch.error_message.find("grid differs from the pre"), std::string::npos) << mismatch.error_message;
  EXPECT_EQ(controller_->status().state, State::kReady);

  auto code_of = [&](ReprocessRequest r) {
    const StartOutcome s = controller_->reprocess(r);
    return s.ok() ? Fault::kNone : s.error->fault;
  };
  ReprocessRequest bad;
  bad.id = pre.id;
  EXPECT_EQ(code_of(bad), Fault::kNoRawFrames);
  bad.id = 9999;
  EXPECT_EQ(code_of(bad), Fault::kMeasurementNotFound);
  bad.id = post.id;
  bad.recipe = "no-such-recipe";
  EXPECT_EQ(code_of(bad), Fault::kRecipeNotFound);
  bad.recipe = keep.name;
  bad.recipe_version = 7;
  EXPECT_EQ(code_of(bad), Fault::kRecipeNotFound);
  same.recipe_version = v1;
  // A frame lost from the source: that reprocessing fails, naming the file,
  // and the tool stays ready with no fault of its own.
  fs::remove(src / "frames" / "frame_005.png");
  const MeasurementRecord broken = reprocess(same);
  EXPECT_EQ(broken.state, RecordState::kFailed);
  EXPECT_EQ(broken.error_code, code(Fault::kStoreCorrupt));
  EXPECT_NE(broken.error_message.find("frame_005.png"), std::string::npos) << broken.error_message;
  EXPECT_EQ(controller_->status().state, State::kReady);
  EXPECT_EQ(controller_->status().last_fault, Fault::kNone);
  EXPECT_EQ(must(controller_->store().get(post.id), "source").state, RecordState::kDone);
}

// The calibration pmdd is started with (docs/config.md): a good one is
// used and recorded by its SHA-256; a stale one, one for another camera, a
// corrupted or a missing file refuse the start with one line naming the
// file and the reason, after which the good one still starts the tool.
TEST(ControllerCalibration, AGoodOneIsUsedAndAStaleForeignOrCorruptOneIsRefusedByName) {
  const fs::path dir = fs::temp_directory_path() / ("pmd_ctl_cal_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  auto config = [&](const fs::path& cal, std::optional<double> max_age) {
    ControllerConfig c;
    c.state_dir = dir / "state";
    c.hardware = default_sim_hardware();
    c.calibration = cal;
    c.calibration_max_age_days = max_age;
    return c;
  };
  auto now_iso = [] {
    const std::time_t t = std::time(nullptr);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
    return std::string(buf);
  };
  CalibrationFile good = test::sample_calibration();
  good.created = now_iso();
  const fs::path good_file = dir / "good.json";
  must(write_calibration_file(good_file, good), "write good");
  {
    auto c = must(Controller::create(config(good_file, 30.0)), "create with a good calibration");
    EXPECT_EQ(c->calibration_id().size(), 64u) << c->calibration_id();
    EXPECT_NE(c->calibration_id(), "sim-truth");
  }
  struct Case {
    const char* what;
    fs::path file;
    std::optional<double> max_age;
    const char* reason;
  };
  CalibrationFile stale = test::sample_calibration();  // created 2025-11-20
  must(write_calibration_file(dir / "stale.json", stale), "write stale");
  CalibrationFile foreign = good;
  foreign.camera.width += 16;
  must(write_calibration_file(dir / "foreign.json", foreign), "write foreign");
  CalibrationFile other_panel = good;
  other_panel.screen.width_px /= 2;
  must(write_calibration_file(dir / "panel.json", other_panel), "write other panel");
  {
    const std::string text = must(read_text(good_file), "read good");
    std::ofstream(dir / "corrupt.json") << text.substr(0, text.size() / 2);
  }
  const Case cases[] = {
      {"stale", dir / "stale.json", 30.0, "days old"},
      {"another camera", dir / "foreign.json", std::nullopt, "camera"},
      {"another screen", dir / "panel.json", std::nullopt, "screen, the display shows"},
      {"corrupted", dir / "corrupt.json", std::nullopt, ""},
      {"missing", dir / "none.json", std::nullopt, ""},
  };
  for (const Case& k : cases) {
    SCOPED_TRACE(k.what);
    auto c = Controller::create(config(k.file, k.max_age));
    ASSERT_FALSE(c.ok());
    const std::string m = c.error().message();
    EXPECT_NE(m.find(k.file.string()), std::string::npos) << m;
    EXPECT_NE(m.find(k.reason), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
  // The good calibration still starts the tool: nothing was left behind.
  EXPECT_TRUE(Controller::create(config(good_file, 30.0)).ok());
  fs::remove_all(dir);
}

// A calibration ages while pmdd runs: once older than
// calibration_max_age_days it is reported (GetStatus's calibration_valid,
// the PLC's CALIBRATION_VALID, one warning event) and every start is refused
// with 304, instead of being used silently.
TEST(ControllerCalibration, AnActiveCalibrationThatAgesPastItsLimitIsReportedAndRefusesStarts) {
  const fs::path dir = fs::temp_directory_path() / ("pmd_ctl_cal_age_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const CalibrationFile cal = test::sample_calibration_made_now();
  must(write_calibration_file(dir / "cal.json", cal), "write");
  ControllerConfig c;
  c.state_dir = dir / "state";
  c.hardware = default_sim_hardware();
  c.calibration = dir / "cal.json";
  c.calibration_max_age_days = 3.0 / 86400.0;  // stale 3 s after it was made
  auto controller = must(Controller::create(c), "create while the calibration is fresh");
  auto events = controller->subscribe(4096);
  EXPECT_TRUE(controller->status().calibration_valid);
  EXPECT_TRUE(controller->status().calibration_problem.empty());
  std::this_thread::sleep_for(4500ms);
  const ToolStatus st = controller->status();
  EXPECT_FALSE(st.calibration_valid);
  EXPECT_NE(st.calibration_problem.find("stale"), std::string::npos) << st.calibration_problem;
  EXPECT_NE(st.calibration_problem.find(cal.created), std::string::npos) << st.calibration_problem;
  (void)controller->status();  // announced once, not at every status
  int warnings = 0;
  while (auto e = events->next(100ms))
    if (e->type == Event::Type::kWarning && e->fault == Fault::kCalibrationInvalid) ++warnings;
  EXPECT_EQ(warnings, 1);
  StartRequest r;
  r.wafer_id = "sim-300-200";
  const StartOutcome s = controller->start(r);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error->fault, Fault::kCalibrationInvalid);
  EXPECT_EQ(code(s.error->fault), 304);
  EXPECT_EQ(s.error->error.field, "calibration");
  EXPECT_TRUE(must(controller->store().query({}), "query").empty()) << "a refused start stores no record";
  controller.reset();
  fs::remove_all(dir);
}

// processing.scheduling and .nice (docs/config.md): the default is the idle
// class at nice 5; a bad value names its field.
TEST(ControllerConfigFile, ProcessingSchedulingIsIdleOrNice) {
  const auto parse = [](const char* text) { return controller_config_from_json(nlohmann::json::parse(text), ""); };
  const auto defaults = must(parse(R"({})"), "no processing section");
  EXPECT_EQ(defaults.processing_priority.scheduling, hal::BulkScheduling::kIdle);
  EXPECT_EQ(defaults.processing_priority.nice, 5);
  const auto nice = must(parse(R"({"processing": {"scheduling": "nice", "nice": 12}})"), "nice 12");
  EXPECT_EQ(nice.processing_priority.scheduling, hal::BulkScheduling::kNice);
  EXPECT_EQ(nice.processing_priority.nice, 12);
  for (const auto& [text, field] : {std::pair{R"({"processing": {"scheduling": "realtime"}})", "processing.scheduling"},
                                    std::pair{R"({"processing": {"scheduling": 1}})", "processing.scheduling"},
                                    std::pair{R"({"processing": {"nice": 20}})", "processing.nice"},
                                    std::pair{R"({"processing": {"priority": 3}})", "processing.priority"}}) {
    const auto r = parse(text);
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_EQ(r.error().field, field) << text << " -> " << r.error().message();
  }
  EXPECT_EQ(parse(R"({"processing": {"scheduling": "realtime"}})").error().reason, "must be \"idle\" or \"nice\", not \"realtime\"");
}

}  // namespace
}  // namespace pmd::controller

namespace pmd::controller {
namespace {

// Repeatability studies: a tool whose simulated camera
// has sensor noise (a fresh draw every capture) measures one wafer five
// times; the last measurement names the other four and its result holds
// the study: per-node standard-deviation maps, each map's observed scatter
// against its predicted sigma, each metric's mean and standard deviation.
TEST(ControllerStudy, FiveMeasurementsOfANoisyToolStoreTheirScatterAndItsHonesty) {
  const fs::path dir = fs::temp_directory_path() / ("pmd_controller_study_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  {
    // The rig of the simulated tool with 0.3 % read noise; the sim wafer ids
    // bring their own surfaces.
    std::ofstream(dir / "scene.json") << R"({"format": "pmd-scene/1", "wafer": {"diameter_mm": 300},
      "surface": {"type": "biconic", "radius_x_mm": -250000.0, "radius_y_mm": -400000.0}, "render": {"read_noise_fs": 0.003}})";
  }
  ControllerConfig c;
  c.state_dir = dir / "state";
  c.hardware = default_sim_hardware();
  c.hardware["sim"]["vblank_hz"] = 240;
  c.hardware["sim"]["scene"] = (dir / "scene.json").string();
  c.frame_timeout = 10000ms;
  auto controller = must(Controller::create(c), "create");
  auto request = [](MeasurementKind kind, const std::vector<std::int64_t>& study_of) {
    StartRequest r;
    r.wafer_id = "sim-300-200";
    r.kind = kind;
    r.study_of = study_of;
    return r;
  };
  auto measure = [&](const std::vector<std::int64_t>& study_of) {
    const StartOutcome s = controller->start(request(MeasurementKind::kSingle, study_of));
    if (!s.ok()) throw std::runtime_error("start: " + s.error->message());
    return must(controller->wait(s.id, 300000ms), "wait");
  };
  std::vector<std::int64_t> ids;
  for (int k = 0; k < 4; ++k) {
    const MeasurementRecord m = measure({});
    ASSERT_EQ(m.state, RecordState::kDone) << m.error_message;
    ids.push_back(m.id);
  }
  // Bad input, refused naming study_of before anything is stored: an
  // unknown id, one named twice, one of another kind.
  const auto before = must(controller->store().query({}), "query").size();
  for (const std::vector<std::int64_t>& bad : {std::vector<std::int64_t>{ids[0], 999}, std::vector<std::int64_t>{ids[0], ids[0]}}) {
    const StartOutcome s = controller->start(request(MeasurementKind::kSingle, bad));
    ASSERT_FALSE(s.ok());
    EXPECT_EQ(s.error->fault, Fault::kStudyInvalid);
    EXPECT_EQ(s.error->error.field, "study_of") << s.error->message();
  }
  {
    const StartOutcome s = controller->start(request(MeasurementKind::kPre, ids));
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error->message().find("not a pre"), std::string::npos) << s.error->message();
  }
  EXPECT_EQ(must(controller->store().query({}), "query").size(), before);

  const MeasurementRecord last = measure(ids);
  ASSERT_EQ(last.state, RecordState::kDone) << last.error_message;
  const fs::path result = controller->store().result_dir(last.id);
  const json summary = must(jf::read_json_file(result / "summary.json"), "summary");
  ASSERT_TRUE(summary.contains("study")) << summary.dump();
  const json& study = summary["study"];
  EXPECT_EQ(study["count"].get<int>(), 5);
  EXPECT_EQ(study["members"].size(), 5u);
  EXPECT_EQ(study["members"].back().get<std::int64_t>(), last.id);
  for (const char* name : {"height", "curvature_x", "curvature_y"}) {
    const json& m = study["maps"][name];
    const double ratio = m["median_ratio"].get<double>();
    std::printf("%s: median scatter %.4g, predicted %.4g %s, ratio %.3f over %d nodes\n", name, m["median_std"].get<double>(),
                m["median_predicted_sigma"].get<double>(), m["unit"].get<std::string>().c_str(), ratio, m["nodes"].get<int>());
    // Five members: the median of a 4-degree-of-freedom sample deviation
    // over the true one is 0.92; an honest map gives about that.
    EXPECT_GE(ratio, 0.7) << name;
    EXPECT_LE(ratio, 1.25) << name;
    EXPECT_TRUE(fs::exists(result / "study" / (std::string(name) + "_std.tif"))) << name;
  }
  const json& bow = study["metrics"]["bow_um"];
  EXPECT_EQ(bow["count"].get<int>(), 5);
  EXPECT_GT(bow["std"].get<double>(), 0.0);  // fresh noise in every capture
  std::printf("bow %.4f um +- %.4f um\n", bow["mean"].get<double>(), bow["std"].get<double>());
  controller.reset();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace pmd::controller

namespace pmd::controller {
namespace {

// A key "//" is a comment wherever it stands (docs/config.md); any other
// unknown key is still refused by name.
TEST(ControllerConfigFile, CommentsAreIgnoredAnywhereAndOtherUnknownKeysAreStillRefused) {
  const auto doc = nlohmann::json::parse(R"({
    "//": ["the simulated tool", "with comments"],
    "capture": {"//": "per pattern", "retries": 3},
    "hardware": {"camera": {"//": "sim", "backend": "sim", "roi": [0, 0, 64, 64]}},
    "plc": {"//": "server", "recipes": {"//": "slot -> recipe", "1": "sim-300"}},
    "list": [{"//": "inside an array", "a": 1}, 2]
  })");
  const nlohmann::json clean = strip_comments(doc);
  EXPECT_EQ(clean, nlohmann::json::parse(R"({
    "capture": {"retries": 3},
    "hardware": {"camera": {"backend": "sim", "roi": [0, 0, 64, 64]}},
    "plc": {"recipes": {"1": "sim-300"}},
    "list": [{"a": 1}, 2]
  })"));
  nlohmann::json part = controller_part(clean);
  part.erase("list");
  const auto c = controller_config_from_json(part, "config");
  ASSERT_TRUE(c.ok()) << c.error().message();
  EXPECT_EQ(c->frame_retries, 3);
  for (const char* key : {"/", "// note", "#"}) {
    nlohmann::json bad = nlohmann::json::parse(R"({"capture": {"retries": 3}})");
    bad["capture"][key] = "x";
    const auto r = controller_config_from_json(strip_comments(bad), "config");
    ASSERT_FALSE(r.ok()) << key;
    EXPECT_EQ(r.error().field, std::string("config.capture.") + key) << r.error().message();
  }
}

}  // namespace
}  // namespace pmd::controller

namespace pmd::controller {
namespace {

// Calibration step 2 on the tool (docs/calibration.md): the flat mirror in
// five of the simulator's poses ("sim-mirror-K"), each captured by the
// tool with a recipe that keeps the raw frames, and the screen calibrated
// from the stored datasets as `pmd-lab calibrate screen` does (decode with
// the eroded mask, every 4th pixel, the inverse-ray adjustment). With the
// sensor noise of CalibrationAccuracy.FiveRenderedPoses* (0.3 %), the
// tool's own captures reach the accuracy asserted there for frames rendered
// offline (screen translation 0.02 mm, rotation and mirror normals
// 0.001 deg), against the simulated rig's truth.
TEST_F(SimToolController, MirrorPosesCapturedByTheToolCalibrateTheScreenToTheOfflineAccuracy) {
  // The rig with the offline test's sensor noise (0.3 % of full scale,
  // fresh per capture), as hardware.sim.scene gives it to the tool.
  sim::Scene noisy = sim::default_scene();
  noisy.render.read_noise_fs = 0.003;
  const fs::path scene_file = dir_ / "noisy-rig.json";
  {
    fs::create_directories(dir_);
    std::ofstream(scene_file) << sim::scene_to_json(noisy).dump();
  }
  controller_.reset();
  ControllerConfig c;
  c.state_dir = dir_ / "state";
  c.hardware = default_sim_hardware();
  c.hardware["sim"]["vblank_hz"] = 240;
  c.hardware["sim"]["scene"] = scene_file.string();
  c.frame_timeout = 10000ms;
  controller_ = must(Controller::create(c), "create");
  Recipe keep = default_sim_recipe(300);
  keep.name = "calibration-pose";
  keep.keep_raw_frames = true;
  keep.capture_only = true;
  must(controller_->store().put_recipe(keep.name, recipe_to_json(keep).dump()), "put");
  // A capture is a single measurement: as a pre it is refused by name
  // before anything is captured.
  StartRequest as_pre;
  as_pre.wafer_id = "sim-mirror-1";
  as_pre.recipe = keep.name;
  as_pre.kind = MeasurementKind::kPre;
  const StartOutcome refused = controller_->start(as_pre);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.error->fault, Fault::kRecipeInvalid);
  EXPECT_EQ(refused.error->error.field, "kind");
  EXPECT_TRUE(must(controller_->store().query(MeasurementQuery{}), "query").empty());
  const sim::Scene rig = world()->scene();
  ASSERT_EQ(rig.render.read_noise_fs, 0.003);
  std::vector<PoseObservations> poses;
  std::vector<MirrorPlane> truth;
  for (int k = 1; k <= 5; ++k) {
    const std::string id = "sim-mirror-" + std::to_string(k);
    SCOPED_TRACE(id);
    const MeasurementRecord m = measure(id, MeasurementKind::kSingle, keep.name);
    ASSERT_EQ(m.state, RecordState::kDone) << m.error_message;
    const fs::path dir = controller_->store().result_dir(m.id);
    // A capture, not a measurement of a wafer: the frames and their
    // decode's counts, no maps, no shape.
    EXPECT_FALSE(fs::exists(dir / "height.tif"));
    EXPECT_FALSE(m.bow_um);
    const json summary = must(jf::read_json_file(dir / "summary.json"), "summary");
    EXPECT_TRUE(summary["capture_only"].get<bool>());
    const Dataset ds = must(read_dataset(dir), "dataset.json");
    DecodeOptions o;
    o.extend_px = 0;  // as pmd-lab calibrate: the eroded mask, nothing fitted
    const DecodeResult d = must(decode_dataset_frames(dir, ds, o), "decode");
    ObservationOptions oo;
    oo.stride_px = 4;
    poses.push_back(must(observations_from_decode(d, id, ds.screen.width_px, ds.screen.height_px, oo), "observations"));
    std::printf("%s: measurement %lld, %zu of %zu pixels decoded (the tool's decode: %lld), %zu correspondences\n", id.c_str(),
                static_cast<long long>(m.id), d.stats.valid, d.stats.pixels, summary["decode"]["valid"].get<long long>(),
                poses.back().size());
    // The mirror's true plane in the camera frame.
    const auto pose = hal::sim::parse_sim_mirror_id(id);
    ASSERT_TRUE(pose);
    const sim::Scene s = sim::mirror_scene(rig, *pose);
    const auto& pl = dynamic_cast<const sim::Plane&>(*s.surface);
    MirrorPlane t;
    t.normal_c = rig.camera.R_wc * Eigen::Vector3d(-pl.slope_x, -pl.slope_y, 1.0).normalized();
    t.distance_mm = -t.normal_c.dot(rig.camera.R_wc * Eigen::Vector3d(0, 0, pl.z0_mm) + rig.camera.t_wc);
    truth.push_back(t);
  }
  ScreenModel panel = rig.screen;
  panel.sag.reset();
  const ScreenCalibration cal = must(calibrate_screen(rig.camera, panel, poses), "screen calibration");
  auto angle_deg = [](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    return std::atan2(a.normalized().cross(b.normalized()).norm(), a.normalized().dot(b.normalized())) * 180.0 / M_PI;
  };
  const double t_mm = (cal.screen.t_sc - rig.screen.t_sc).norm();
  // |A - B|_F = 2 sqrt(2) sin(theta / 2)
  const double r_deg = 2.0 * std::asin(std::min(1.0, (cal.screen.R_sc - rig.screen.R_sc).norm() / (2.0 * std::sqrt(2.0)))) * 180.0 / M_PI;
  double n_deg = 0;
  for (std::size_t k = 0; k < truth.size(); ++k) n_deg = std::max(n_deg, angle_deg(cal.mirrors[k].normal_c, truth[k].normal_c));
  const BundleUncertainty& U = cal.bundle.uncertainty;
  std::printf("the tool's five poses: screen t %.4f mm off (1-sigma %.4f), rotation %.5f deg (1-sigma %.5f), worst normal "
              "%.5f deg; residual RMS %.4f screen px; calibration %.2f s\n",
              t_mm, U.screen_translation_mm.norm(), r_deg, U.screen_rotation_deg.norm(), n_deg, cal.bundle.residuals[0].rms_px,
              cal.time_s);
  EXPECT_LE(t_mm, 0.02);
  EXPECT_LE(r_deg, 0.001);
  EXPECT_LE(n_deg, 0.001);
}

}  // namespace
}  // namespace pmd::controller
