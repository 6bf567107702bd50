// The controller's parts that need no store: recipes (strict schema), the
// fault table against docs/errors.md, the event bus, simulated wafer ids.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <set>
#include <fstream>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "controller/events.hpp"
#include "controller/faults.hpp"
#include "controller/recipe.hpp"
#include "controller/tool_state.hpp"
#include "hal/sim/sim_wafer.hpp"
#include "metrology/analysis/curvature.hpp"

namespace pmd::controller {
namespace {

using hal::sim::parse_sim_wafer_id;
using hal::sim::sim_film_stress_mpa;
using hal::sim::SimFilm;
using hal::sim::SimWafer;

using nlohmann::json;
using namespace std::chrono_literals;

json good_recipe() {
  return json{{"name", "oxide-300"},
              {"wafer", {{"diameter_mm", 300}, {"edge_exclusion_mm", 3}}},
              {"grid_mm", 0.5},
              {"fringes", {{"periods_u_px", {4224, 264, 32}}, {"periods_v_px", {2376, 144, 32}}, {"steps", 8}}},
              {"camera", {{"exposure_us", 15000}, {"gain_db", 0}, {"settle_ms", 30}}},
              {"substrate", {{"material", "si100"}, {"thickness_um", 775}}},
              {"film", {{"thickness_nm", 500}}},
              {"kind", "post"},
              {"limits", {{"stress_mpa", {{"min", 150}, {"max", 250}}}, {"bow_um", {{"max", 100}}}}},
              {"keep_raw_frames", true}};
}

TEST(Recipe, RoundTrip) {
  auto r = recipe_from_json(good_recipe());
  ASSERT_TRUE(r.ok()) << r.error().message();
  EXPECT_EQ(r->kind, MeasurementKind::kPost);
  EXPECT_EQ(*r->stress_mpa.max, 250);
  auto again = recipe_from_json(recipe_to_json(*r));
  ASSERT_TRUE(again.ok()) << again.error().message();
  EXPECT_EQ(recipe_to_json(*again), recipe_to_json(*r));
  EXPECT_NEAR(*r->biaxial_modulus_pa(), 180.5e9, 0.1e9);
}

Error bad(const std::function<void(json&)>& edit) {
  json j = good_recipe();
  edit(j);
  auto r = recipe_from_json(j);
  EXPECT_FALSE(r.ok()) << j.dump();
  return r.ok() ? Error{} : r.error();
}

TEST(Recipe, EveryBadInputNamesTheField) {
  EXPECT_EQ(bad([](json& j) { j["grid_mm"] = "fine"; }).field, "recipe.grid_mm");
  EXPECT_EQ(bad([](json& j) { j["fringes"]["stepz"] = 8; }).field, "recipe.fringes.stepz");
  EXPECT_EQ(bad([](json& j) { j["colour"] = "blue"; }).field, "recipe.colour");
  EXPECT_EQ(bad([](json& j) { j["fringes"]["steps"] = 2; }).field, "recipe.fringes.steps");
  EXPECT_EQ(bad([](json& j) { j["wafer"]["diameter_mm"] = 5000; }).field, "recipe.wafer.diameter_mm");
  EXPECT_EQ(bad([](json& j) { j["grid_mm"] = 0.01; }).field, "recipe.grid_mm");
  EXPECT_EQ(bad([](json& j) { j["camera"]["exposure_us"] = -1; }).field, "recipe.camera.exposure_us");
  EXPECT_EQ(bad([](json& j) { j["substrate"]["youngs_gpa"] = 130; }).field, "recipe.substrate");
  EXPECT_EQ(bad([](json& j) { j["substrate"]["material"] = "unobtainium"; }).field, "recipe.substrate.material");
  EXPECT_EQ(bad([](json& j) { j["film"]["thickness_nm"] = 1e9; }).field, "recipe.film.thickness_nm");
  EXPECT_EQ(bad([](json& j) { j["kind"] = "during"; }).field, "recipe.kind");
  EXPECT_EQ(bad([](json& j) { j["limits"]["bow_um"] = {{"min", 5}, {"max", 1}}; }).field, "recipe.limits.bow_um.min");
  EXPECT_EQ(bad([](json& j) { j["name"] = "../etc"; }).field, "recipe.name");
  EXPECT_EQ(bad([](json& j) { j["fringes"].erase("periods_v_px"); }).field, "recipe.fringes.periods_v_px");
  EXPECT_EQ(bad([](json& j) { j["fringes"]["steps"] = 64; j["fringes"]["periods_u_px"] = {1, 2, 3, 4, 5, 6}; }).field,
            "recipe.fringes.periods_u_px");
  EXPECT_EQ(bad([](json& j) { j.erase("substrate"); }).field, "recipe.substrate");
}

// Every quality limit: its figure on the passing side passes, on the
// failing side fails with the figure and the limit named, and a figure
// that was not formed (NaN) fails rather than passes.
// The figures of a good measurement, each well inside its default gate.
QualityFigures good_figures() {
  QualityFigures f;
  f.valid_fraction = 0.93;
  f.decoded_fraction = 0.4;
  f.order_error_fraction = 0.0;
  f.modulation_median = 0.3;
  f.screen_sigma_median_px = 0.05;
  f.integration_residual_rad = 2e-5;
  f.rc_last_change_um = 0.01;
  return f;
}

TEST(QualityGates, EachLimitFailsItsFigureAndNamesIt) {
  const QualityFigures good = good_figures();
  const QualityLimits limits;
  ASSERT_TRUE(judge_quality(good, limits).passed()) << judge_quality(good, limits).failures();
  struct Case {
    const char* limit;
    std::function<void(QualityFigures&)> spoil;
  };
  const Case cases[] = {
      {"min_valid_fraction", [](QualityFigures& f) { f.valid_fraction = 0.058; }},
      {"max_order_error_fraction", [&](QualityFigures& f) { f.order_error_fraction = 2 * limits.max_order_error_fraction; }},
      {"min_modulation", [&](QualityFigures& f) { f.modulation_median = 0.5 * limits.min_modulation; }},
      {"max_screen_sigma_px", [&](QualityFigures& f) { f.screen_sigma_median_px = 2 * limits.max_screen_sigma_px; }},
      {"max_integration_residual_rad", [&](QualityFigures& f) { f.integration_residual_rad = 2 * limits.max_integration_residual_rad; }},
      {"max_rc_change_um", [&](QualityFigures& f) { f.rc_last_change_um = 2 * limits.max_rc_change_um; }},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.limit);
    QualityFigures f = good;
    c.spoil(f);
    const QualityReport r = judge_quality(f, limits);
    EXPECT_FALSE(r.passed());
    EXPECT_NE(r.failures().find(c.limit), std::string::npos) << r.failures();
    const json j = quality_report_to_json(r);
    ASSERT_EQ(j["failed"].size(), 1u);
    EXPECT_EQ(j["failed"][0], c.limit);
    EXPECT_FALSE(j["passed"].get<bool>());
  }
  QualityFigures unformed = good;
  unformed.modulation_median = std::nan("");
  EXPECT_FALSE(judge_quality(unformed, limits).passed());
  EXPECT_NE(judge_quality(unformed, limits).failures().find("not formed"), std::string::npos);
  // A stored result older than the figure is judged without it.
  EXPECT_TRUE(judge_quality(unformed, limits, true).passed());
}

TEST(QualityGates, StoredFiguresReadBackAndOldSummariesGiveWhatTheyHave) {
  const QualityFigures f = good_figures();
  const json summary{{"quality", quality_report_to_json(judge_quality(f, QualityLimits{}))}};
  const QualityFigures back = quality_figures_from_summary(summary);
  EXPECT_EQ(back.valid_fraction, f.valid_fraction);
  EXPECT_EQ(back.modulation_median, f.modulation_median);
  EXPECT_EQ(back.rc_last_change_um, f.rc_last_change_um);
  // The summary of a result written before the quality block.
  const json old{{"metrics", {{"valid_fraction", 0.058}}},
                 {"integration", {{"residual_rms_rad", 1e-5}}},
                 {"decode", {{"pixels", 1000}, {"valid", 60}, {"order_errors", 1}}}};
  const QualityFigures o = quality_figures_from_summary(old);
  EXPECT_EQ(o.valid_fraction, 0.058);
  EXPECT_TRUE(std::isnan(o.modulation_median));
  const QualityReport r = judge_quality(o, QualityLimits{}, true);
  EXPECT_FALSE(r.passed());
  EXPECT_NE(r.failures().find("min_valid_fraction"), std::string::npos);
}

TEST(Recipe, QualityLimitsAreReadCheckedAndWrittenBack) {
  json given = good_recipe();
  given["quality"] = {{"min_valid_fraction", 0.7}, {"max_screen_sigma_px", 0.2}};
  auto r = recipe_from_json(given);
  ASSERT_TRUE(r.ok()) << r.error().message();
  EXPECT_EQ(r->quality.min_valid_fraction, 0.7);
  EXPECT_EQ(r->quality.max_screen_sigma_px, 0.2);
  EXPECT_EQ(r->quality.min_modulation, QualityLimits{}.min_modulation);  // the default where not given
  EXPECT_EQ(recipe_from_json(recipe_to_json(*r))->quality.min_valid_fraction, 0.7);
  EXPECT_EQ(bad([](json& j) { j["quality"] = {{"min_valid_fraction", 1.5}}; }).field, "recipe.quality.min_valid_fraction");
  EXPECT_EQ(bad([](json& j) { j["quality"] = {{"min_valid_fraction", -0.1}}; }).field, "recipe.quality.min_valid_fraction");
  EXPECT_EQ(bad([](json& j) { j["quality"] = {{"max_screen_sigma_px", 0}}; }).field, "recipe.quality.max_screen_sigma_px");
  EXPECT_EQ(bad([](json& j) { j["quality"] = {{"max_rc_change_um", "small"}}; }).field, "recipe.quality.max_rc_change_um");
  EXPECT_EQ(bad([](json& j) { j["quality"] = {{"min_valid_fractoin", 0.5}}; }).field, "recipe.quality.min_valid_fractoin");
  EXPECT_EQ(bad([](json& j) { j["quality"] = 0.5; }).field, "recipe.quality");
}

// The stress model: stoney by default, nonlocal with a
// Poisson ratio (the material's or the recipe's), anything else refused.
TEST(Recipe, TheStressModelIsStoneyOrNonlocalWithAPoissonRatio) {
  EXPECT_EQ(recipe_from_json(good_recipe())->stress_model, "stoney");
  json given = good_recipe();
  given["analysis"] = {{"stress_model", "nonlocal"}};
  auto r = recipe_from_json(given);
  ASSERT_TRUE(r.ok()) << r.error().message();
  EXPECT_EQ(r->stress_model, "nonlocal");
  EXPECT_EQ(recipe_from_json(recipe_to_json(*r))->stress_model, "nonlocal");
  const Error unknown = bad([](json& j) { j["analysis"] = {{"stress_model", "finite-element"}}; });
  EXPECT_EQ(unknown.field, "recipe.analysis.stress_model");
  // A substrate given by its biaxial modulus alone has no Poisson ratio.
  const Error no_nu = bad([](json& j) {
    j["substrate"] = {{"biaxial_modulus_gpa", 180.5}, {"thickness_um", 775}};
    j["analysis"] = {{"stress_model", "nonlocal"}};
  });
  EXPECT_EQ(no_nu.field, "recipe.analysis.stress_model");
  EXPECT_NE(no_nu.reason.find("Poisson"), std::string::npos) << no_nu.reason;
}

TEST(Recipe, ResolutionIsTheEstimatorsSupportAndBadOnesAreRefusedByName) {
  json given = good_recipe();
  given["analysis"] = {{"resolution_mm", 5.0}};
  auto r = recipe_from_json(given);
  ASSERT_TRUE(r.ok()) << r.error().message();
  EXPECT_EQ(r->resolution_mm, 5.0);
  EXPECT_EQ(recipe_from_json(recipe_to_json(*r))->resolution_mm, 5.0);
  EXPECT_EQ(recipe_from_json(good_recipe())->resolution_mm, kDefaultResolutionMm);
  // Windows: the odd node count nearest resolution / grid, a tie the smaller.
  EXPECT_EQ(*curvature_window_for(2.5, 0.5, 150, "r"), 5);
  EXPECT_EQ(*curvature_window_for(5.0, 0.5, 150, "r"), 9);
  EXPECT_EQ(*curvature_window_for(5.4, 0.5, 150, "r"), 11);
  EXPECT_EQ(*curvature_window_for(1.0, 0.5, 150, "r"), 3);
  EXPECT_EQ(*curvature_window_for(10.0, 1.0, 150, "r"), 9);
  const auto field = [](double v) {
    return bad([v](json& j) { j["analysis"] = {{"resolution_mm", v}}; });
  };
  const Error below = field(0.9);  // under two 0.5 mm nodes
  EXPECT_EQ(below.field, "recipe.analysis.resolution_mm");
  EXPECT_NE(below.reason.find("two grid nodes"), std::string::npos) << below.reason;
  const Error above = field(151);  // above the 300 mm wafer's radius
  EXPECT_EQ(above.field, "recipe.analysis.resolution_mm");
  EXPECT_NE(above.reason.find("radius"), std::string::npos) << above.reason;
  EXPECT_EQ(field(std::nan("")).field, "recipe.analysis.resolution_mm");
  EXPECT_EQ(bad([](json& j) { j["analysis"] = {{"resolution_mm", "fine"}}; }).field, "recipe.analysis.resolution_mm");
  EXPECT_EQ(bad([](json& j) { j["analysis"] = {{"smoothing_mm", 5}}; }).field, "recipe.analysis.smoothing_mm");
  // A window above 101 nodes on a fine grid.
  EXPECT_EQ(bad([](json& j) {
              j["grid_mm"] = 0.1;
              j["analysis"] = {{"resolution_mm", 20}};
            }).field,
            "recipe.analysis.resolution_mm");
}

TEST(Recipe, DieGridAndDieLimitsAreReadAndBadOnesAreRefusedByName) {
  json given = good_recipe();
  given["dies"] = {{"pitch_x_mm", 20}, {"pitch_y_mm", 25}, {"offset_x_mm", 10}, {"min_valid_fraction", 0.8}};
  given["limits"]["die_stress_mpa"] = {{"min", 150}, {"max", 250}};
  auto r = recipe_from_json(given);
  ASSERT_TRUE(r.ok()) << r.error().message();
  ASSERT_TRUE(r->dies);
  EXPECT_EQ(r->dies->pitch_y_mm, 25);
  EXPECT_EQ(r->dies->edge_exclusion_mm, 3);  // the wafer's, when not given
  EXPECT_EQ(*r->die_stress_mpa.max, 250);
  const auto again = recipe_from_json(recipe_to_json(*r));
  ASSERT_TRUE(again.ok()) << again.error().message();
  EXPECT_EQ(recipe_to_json(*again), recipe_to_json(*r));
  const auto with_dies = [](const json& dies) {
    return bad([dies](json& j) { j["dies"] = dies; });
  };
  EXPECT_EQ(with_dies({{"pitch_x_mm", 0}}).field, "recipe.dies.pitch_x_mm");
  EXPECT_EQ(with_dies({{"pitch_x_mm", 400}}).field, "recipe.dies.pitch_x_mm");  // above the 300 mm wafer
  EXPECT_EQ(with_dies({{"pitch_y_mm", 20}}).field, "recipe.dies.pitch_x_mm");   // required
  EXPECT_EQ(with_dies({{"pitch_x_mm", 20}, {"size_x_mm", 25}}).field, "recipe.dies.size_x_mm");
  EXPECT_EQ(with_dies({{"pitch_x_mm", 20}, {"offset_y_mm", 15}}).field, "recipe.dies.offset_y_mm");
  EXPECT_EQ(with_dies({{"pitch_x_mm", 20}, {"min_valid_fraction", 0}}).field, "recipe.dies.min_valid_fraction");
  EXPECT_EQ(with_dies({{"pitch_x_mm", 20}, {"pitch", 20}}).field, "recipe.dies.pitch");
  // A grid that does not fit the wafer: no die lies whole inside it.
  const Error none = with_dies({{"pitch_x_mm", 250}, {"pitch_y_mm", 250}});
  EXPECT_EQ(none.field, "recipe.dies");
  EXPECT_NE(none.reason.find("no die"), std::string::npos) << none.reason;
  // Die limits without dies.
  EXPECT_EQ(bad([](json& j) { j["limits"]["die_warp_um"] = {{"max", 1}}; }).field, "recipe.limits.die_warp_um");
}

TEST(Faults, NumbersAreUniqueAndDocMatchesTable) {
  std::set<int> seen;
  for (const auto& f : fault_table()) EXPECT_TRUE(seen.insert(code(f.fault)).second) << code(f.fault);
  const std::string doc_path = std::string(PMD_SOURCE_DIR) + "/docs/errors.md";
  const std::string want = errors_markdown();
  if (std::getenv("PMD_WRITE_ERRORS_DOC") != nullptr) std::ofstream(doc_path) << want;
  std::ifstream f(doc_path);
  std::stringstream have;
  have << f.rdbuf();
  EXPECT_EQ(have.str(), want) << "docs/errors.md differs from the fault table: PMD_WRITE_ERRORS_DOC=1 rewrites it";
}

// Every pair of states: a change is allowed exactly when the table has it
// (or it is no change), and docs/architecture.md lists the same table.
TEST(StateTable, AllowsItsRowsAndNothingElseAndIsTheDocsTable) {
  const State all[] = {State::kIdle, State::kReady, State::kLoading, State::kCapturing, State::kProcessing, State::kDone, State::kError, State::kAborting};
  std::set<std::pair<State, State>> rows;
  for (const Transition& t : transition_table()) {
    EXPECT_NE(t.from, t.to) << to_string(t.from);
    EXPECT_TRUE(rows.insert({t.from, t.to}).second) << to_string(t.from) << " -> " << to_string(t.to) << " twice";
    EXPECT_NE(std::string(t.why), "");
  }
  int allowed_changes = 0;
  for (State from : all)
    for (State to : all) {
      const bool want = from == to || rows.count({from, to}) > 0;
      EXPECT_EQ(allowed(from, to), want) << to_string(from) << " -> " << to_string(to);
      allowed_changes += from != to && allowed(from, to);
    }
  EXPECT_EQ(allowed_changes, static_cast<int>(rows.size()));
  // No state the controller can enter without leaving it again, but the idle start.
  for (State s : all) {
    const bool enters = std::any_of(rows.begin(), rows.end(), [&](const auto& r) { return r.second == s; });
    const bool leaves = std::any_of(rows.begin(), rows.end(), [&](const auto& r) { return r.first == s; });
    if (enters) {
      EXPECT_TRUE(leaves) << to_string(s) << " is a dead end";
    }
  }
  std::ifstream f(std::string(PMD_SOURCE_DIR) + "/docs/architecture.md");
  std::stringstream doc;
  doc << f.rdbuf();
  EXPECT_NE(doc.str().find(state_table_markdown()), std::string::npos)
      << "docs/architecture.md \"States\" differs from controller/tool_state.cpp; the table is:\n" << state_table_markdown();
}

TEST(Events, ASlowSubscriberLosesOldEventsAndIsTold) {
  EventBus bus;
  auto fast = bus.subscribe(1000);
  auto slow = bus.subscribe(4);
  for (int k = 0; k < 10; ++k) {
    Event e;
    e.type = Event::Type::kProgress;
    e.progress_percent = k;
    bus.publish(e);
  }
  // The fast one has all ten, in order.
  for (int k = 0; k < 10; ++k) EXPECT_EQ(fast->next(100ms)->progress_percent, k);
  // The slow one is told it lost six, then gets the newest four.
  auto first = slow->next(100ms);
  ASSERT_TRUE(first);
  EXPECT_EQ(first->type, Event::Type::kLost);
  EXPECT_EQ(first->lost, 6u);
  for (int k = 6; k < 10; ++k) EXPECT_EQ(slow->next(100ms)->progress_percent, k);
  EXPECT_FALSE(slow->next(10ms));
}

TEST(Events, PublishNeverWaitsForASubscriber) {
  EventBus bus;
  auto stalled = bus.subscribe(8);  // never read
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < 100000; ++k) bus.publish(Event{});
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 5s);  // bounded work per event, no wait
  EXPECT_EQ(stalled->lost(), 100000u - 8u);
}

// The sequencer and the worker publish from their own threads: every
// subscriber still gets the events in the bus's numbering, the same order
// for all (a client must not see "decode" before the state "processing"
// that came first).
TEST(Events, ConcurrentPublishersGiveEverySubscriberTheBusOrder) {
  constexpr int kEach = 20000;
  EventBus bus;
  auto a = bus.subscribe(4 * kEach), b = bus.subscribe(4 * kEach);
  auto publish = [&] {
    for (int k = 0; k < kEach; ++k) bus.publish(Event{});
  };
  std::thread one(publish), two(publish);
  one.join();
  two.join();
  for (auto* s : {a.get(), b.get()}) {
    std::uint64_t last = 0;
    int out_of_order = 0;
    for (int k = 0; k < 2 * kEach; ++k) {
      const auto e = s->next(100ms);
      ASSERT_TRUE(e);
      if (e->sequence != last + 1) ++out_of_order;
      last = e->sequence;
    }
    EXPECT_EQ(out_of_order, 0);
  }
}

TEST(SimWafer, Ids) {
  auto w = parse_sim_wafer_id("sim-300-200");
  ASSERT_TRUE(w);
  EXPECT_EQ(w->diameter_mm, 300);
  EXPECT_EQ(w->stress_mpa, 200);
  EXPECT_FALSE(w->patterned);
  w = parse_sim_wafer_id("sim-200--150-patterned");
  ASSERT_TRUE(w);
  EXPECT_EQ(w->diameter_mm, 200);
  EXPECT_EQ(w->stress_mpa, -150);
  EXPECT_TRUE(w->patterned);
  EXPECT_EQ(w->film, SimFilm::kUniform);
  w = parse_sim_wafer_id("sim-300-200-radial");
  ASSERT_TRUE(w);
  EXPECT_EQ(w->stress_mpa, 200);
  EXPECT_EQ(w->film, SimFilm::kRadial);
  w = parse_sim_wafer_id("sim-200--150-hotspot-patterned");
  ASSERT_TRUE(w);
  EXPECT_EQ(w->stress_mpa, -150);
  EXPECT_EQ(w->film, SimFilm::kHotSpot);
  EXPECT_TRUE(w->patterned);
  EXPECT_EQ(parse_sim_wafer_id("sim-300-100-gradient")->film, SimFilm::kGradient);
  // The truth: the id's stress at the centre, the profile's elsewhere.
  EXPECT_DOUBLE_EQ(sim_film_stress_mpa(*parse_sim_wafer_id("sim-300-200-radial"), 0, 0), 200.0);
  EXPECT_DOUBLE_EQ(sim_film_stress_mpa(*parse_sim_wafer_id("sim-300-200-radial"), 150, 0), 300.0);
  EXPECT_DOUBLE_EQ(sim_film_stress_mpa(*parse_sim_wafer_id("sim-300-100-gradient"), -150, 0), 70.0);
  EXPECT_DOUBLE_EQ(sim_film_stress_mpa(*parse_sim_wafer_id("sim-300-200"), 90, 40), 200.0);
  for (const char* no : {"W123", "sim-250-10", "sim-300-", "sim-300-abc", "sim--200", "sim-300-200-shiny",
                         "sim-300-200-patterned-radial", "sim-300-radial", "sim-300-200-radial-hotspot"})
    EXPECT_FALSE(parse_sim_wafer_id(no)) << no;
}

}  // namespace
}  // namespace pmd::controller

namespace pmd::controller {
namespace {

// A capture-only recipe (a calibration view): read, written back, and
// refused by name without the frames it keeps or as a pre or post.
TEST(Recipe, CaptureOnlyKeepsTheFramesOfASingleMeasurement) {
  json j = good_recipe();
  j["kind"] = "single";
  j["capture_only"] = true;
  auto r = recipe_from_json(j);
  ASSERT_TRUE(r.ok()) << r.error().message();
  EXPECT_TRUE(r->capture_only);
  EXPECT_TRUE(recipe_from_json(recipe_to_json(*r))->capture_only);
  EXPECT_FALSE(recipe_to_json(*recipe_from_json(good_recipe())).contains("capture_only"));  // earlier recipes' JSON unchanged
  j["keep_raw_frames"] = false;
  Error e = recipe_from_json(j).error();
  EXPECT_EQ(e.field, "recipe.capture_only");
  EXPECT_NE(e.reason.find("needs keep_raw_frames"), std::string::npos) << e.reason;
  j["keep_raw_frames"] = true;
  j["kind"] = "post";
  e = recipe_from_json(j).error();
  EXPECT_EQ(e.field, "recipe.capture_only");
  EXPECT_NE(e.reason.find("not a post"), std::string::npos) << e.reason;
  j["kind"] = "single";
  j["capture_only"] = "yes";
  EXPECT_EQ(recipe_from_json(j).error().field, "recipe.capture_only");
}

// "sim-mirror-K": the simulator's mirror pose K, 1 .. 12, nothing else.
TEST(SimWafer, MirrorIds) {
  const auto poses = sim::calibration_mirror_poses();
  ASSERT_EQ(poses.size(), 12u);
  for (std::size_t k = 1; k <= poses.size(); ++k) {
    const auto p = hal::sim::parse_sim_mirror_id("sim-mirror-" + std::to_string(k));
    ASSERT_TRUE(p) << k;
    EXPECT_EQ(p->tilt_x_deg, poses[k - 1].tilt_x_deg);
    EXPECT_EQ(p->z0_mm, poses[k - 1].z0_mm);
  }
  for (const char* id : {"sim-mirror-0", "sim-mirror-13", "sim-mirror-01", "sim-mirror-", "sim-mirror-1x", "sim-mirror--1", "sim-mirror-100"})
    EXPECT_FALSE(hal::sim::parse_sim_mirror_id(id)) << id;
  EXPECT_FALSE(parse_sim_wafer_id("sim-mirror-3")) << "a mirror is not a wafer";
  // "sim-board-K": the board views, whose count the camera decides when placed.
  EXPECT_EQ(hal::sim::parse_sim_board_id("sim-board-7"), 7);
  for (const char* id : {"sim-board-0", "sim-board-07", "sim-board-", "sim-board-x", "sim-board-100"})
    EXPECT_FALSE(hal::sim::parse_sim_board_id(id)) << id;
  const sim::Scene rig = sim::default_scene();
  const std::size_t views = sim::calibration_board_poses(rig.camera).size();
  EXPECT_EQ(views, 25u);
  const auto beyond = hal::sim::sim_board_image(static_cast<int>(views) + 1, rig);
  ASSERT_FALSE(beyond.ok());
  EXPECT_EQ(beyond.error().field, "wafer_id");
}

}  // namespace
}  // namespace pmd::controller
