// The controller's parts that need no store: recipes (strict schema), the
// fault table against docs/errors.md, the event bus, simulated wafer ids.
#include <gtest/gtest.h>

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
#include "controller/sim_wafer.hpp"

namespace pmd::controller {
namespace {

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
  for (const char* no : {"W123", "sim-250-10", "sim-300-", "sim-300-abc", "sim--200", "sim-300-200-shiny"}) EXPECT_FALSE(parse_sim_wafer_id(no)) << no;
}

}  // namespace
}  // namespace pmd::controller
