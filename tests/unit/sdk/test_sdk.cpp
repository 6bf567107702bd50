// pmd::Client against a live pmdd (live_pmdd.hpp): a recipe put with the
// engineer's token, a pre and a post of the simulated wafer sim-300-200
// with its built-in recipe, the listing, every map of the post fetched and
// compared bit for bit with the result directory (TIFF bytes) and with the
// TIFF's values (RAW_F32LE), a fetch stopped after its first chunk and
// resumed, and the refusals a client must tell apart.
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>

#include <gtest/gtest.h>

#include "dataset/images.hpp"
#include "live_pmdd.hpp"
#include "pmd/client.hpp"
#include "pmd/protocol/crc32c.hpp"

namespace {

namespace fs = std::filesystem;
using pmd::test::LivePmdd;

std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

bool answers(const std::string& target) {
  pmd::ConnectOptions o;
  o.target = target;
  o.connect_timeout = std::chrono::milliseconds(500);
  return pmd::Client::connect(o).ok();
}

std::unique_ptr<pmd::Client> must_connect(const LivePmdd& d, const std::string& role, std::uint32_t chunk_bytes = 0) {
  pmd::ConnectOptions o;
  o.target = d.target();
  o.role = role;
  o.chunk_bytes = chunk_bytes;
  auto c = pmd::Client::connect(o);
  if (!c.ok()) {
    ADD_FAILURE() << "connect as " << role << ": " << c.error().describe();
    return nullptr;
  }
  EXPECT_EQ((*c)->role(), role);
  return std::move(*c);
}

constexpr const char* kRecipe = R"({
  "name": "sdk-test-300",
  "description": "the SDK test's recipe",
  "wafer": {"diameter_mm": 300},
  "substrate": {"material": "si100", "thickness_um": 775},
  "film": {"thickness_nm": 500},
  "kind": "single"
})";

TEST(SdkLive, MeasuresPreAndPostAndFetchesEveryMapBitForBit) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();

  // Recipes: the engineer stores one; a viewer may read but not store.
  auto engineer = must_connect(pmdd, "engineer");
  ASSERT_TRUE(engineer);
  auto put = engineer->put_recipe(kRecipe);
  ASSERT_TRUE(put.ok()) << put.error().describe();
  EXPECT_EQ(put->name(), "sdk-test-300");
  EXPECT_TRUE(put->created());
  auto again = engineer->put_recipe(kRecipe);
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again->created());
  EXPECT_EQ(again->version(), put->version());
  auto got = engineer->get_recipe("sdk-test-300");
  ASSERT_TRUE(got.ok()) << got.error().describe();
  EXPECT_EQ(got->json(), kRecipe);
  auto recipes = engineer->list_recipes();
  ASSERT_TRUE(recipes.ok());
  std::set<std::string> names;
  for (const auto& r : *recipes) names.insert(r.name());
  EXPECT_TRUE(names.count("sdk-test-300") && names.count("sim-300")) << names.size();
  auto bad = engineer->validate_recipe(R"({"name": "x", "fringes": {"steps": 2}})");
  ASSERT_TRUE(bad.ok());
  EXPECT_FALSE(bad->valid());
  EXPECT_EQ(bad->error().code(), 401u);
  auto wrong_put = engineer->put_recipe(R"({"name": "x", "fringes": {"steps": 2}})");
  ASSERT_FALSE(wrong_put.ok());
  EXPECT_EQ(wrong_put.error().grpc_code, 3);
  EXPECT_EQ(wrong_put.error().fault_code, 401u);
  EXPECT_FALSE(wrong_put.error().field.empty());
  EXPECT_FALSE(wrong_put.error().action.empty());

  auto viewer = must_connect(pmdd, "viewer");
  ASSERT_TRUE(viewer);
  auto denied = viewer->put_recipe(kRecipe);
  ASSERT_FALSE(denied.ok());
  EXPECT_EQ(denied.error().grpc_code, 7);  // PERMISSION_DENIED
  EXPECT_EQ(denied.error().field, "authorization");
  EXPECT_TRUE(denied.error().auth_failed());

  // Measure: pre, then post of the simulated wafer, its built-in recipe.
  auto op = must_connect(pmdd, "operator", 256 * 1024);
  ASSERT_TRUE(op);
  EXPECT_TRUE(op->cached_info().simulated());
  pmd::StartOptions s;
  s.wafer_id = "sim-300-200";
  s.lot = "LOT-SDK";
  s.slot = 3;
  s.kind = pmd::v1::MEASUREMENT_KIND_PRE;
  auto pre = op->start(s);
  ASSERT_TRUE(pre.ok()) << pre.error().describe();
  EXPECT_EQ(pre->state(), pmd::v1::MEASUREMENT_STATE_RUNNING);
  int progress_messages = 0;
  auto pre_done = op->watch(pre->id(), [&](const pmd::v1::MeasurementProgress& p) {
    if (!p.ended()) ++progress_messages;
    return true;
  });
  ASSERT_TRUE(pre_done.ok()) << pre_done.error().describe();
  ASSERT_EQ(pre_done->state(), pmd::v1::MEASUREMENT_STATE_DONE) << pre_done->error_message();
  EXPECT_GT(progress_messages, 0);
  EXPECT_TRUE(pre_done->has_bow_um());

  // The tool is busy while a measurement runs: a second start is refused.
  s.kind = pmd::v1::MEASUREMENT_KIND_POST;
  auto post = op->start(s);
  ASSERT_TRUE(post.ok()) << post.error().describe();
  auto busy = op->start(s);
  if (!busy.ok()) {
    EXPECT_EQ(busy.error().fault_code, 405u) << busy.error().describe();
    EXPECT_EQ(busy.error().grpc_code, 9);
  }
  auto post_done = op->wait(post->id(), std::chrono::minutes(5));
  ASSERT_TRUE(post_done.ok()) << post_done.error().describe();
  ASSERT_EQ(post_done->state(), pmd::v1::MEASUREMENT_STATE_DONE) << post_done->error_message();
  EXPECT_EQ(post_done->pre_id(), pre->id());
  ASSERT_TRUE(post_done->has_stress_mean_mpa());
  EXPECT_NEAR(post_done->stress_mean_mpa(), 200.0, 20.0);
  if (busy.ok()) (void)op->wait(busy->id());

  // Listing: both, newest first; a filter that matches none; paging by 1.
  pmd::v1::MeasurementFilter f;
  f.set_wafer_id("sim-300-200");
  f.set_state(pmd::v1::MEASUREMENT_STATE_DONE);
  auto listed = viewer->list(f);
  ASSERT_TRUE(listed.ok()) << listed.error().describe();
  ASSERT_GE(listed->size(), 2u);
  EXPECT_GT((*listed)[0].id(), (*listed)[1].id());
  std::set<std::int64_t> ids;
  for (const auto& m : *listed) ids.insert(m.id());
  EXPECT_TRUE(ids.count(pre->id()) && ids.count(post->id()));
  auto first = viewer->list(f, 1);
  ASSERT_TRUE(first.ok());
  EXPECT_EQ(first->size(), 1u);
  pmd::v1::MeasurementFilter none;
  none.set_wafer_id("no-such-wafer");
  auto empty = viewer->list(none);
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE(empty->empty());

  // Every map of the post, TIFF and values, against the result directory.
  auto summary = viewer->summary(post->id());
  ASSERT_TRUE(summary.ok()) << summary.error().describe();
  std::set<std::string> maps;
  for (const auto& m : summary->maps()) maps.insert(m.name());
  for (const char* want : {"height", "slope_x", "slope_y", "curvature_x", "curvature_y", "mean_curvature", "stress_x", "stress_y",
                           "stress_mean", "height_change", "mean_curvature_change"})
    EXPECT_TRUE(maps.count(want)) << want;
  const fs::path dir = pmdd.state_dir() / "results" / std::to_string(post->id());
  for (const auto& info : summary->maps()) {
    SCOPED_TRACE(info.name());
    fs::path file = dir / (info.name() + ".tif");
    if (!fs::exists(file)) file = dir / "stress" / (info.name() + ".tif");
    ASSERT_TRUE(fs::exists(file)) << file;
    const std::string stored = read_bytes(file);
    auto tiff = op->fetch_map_bytes(post->id(), info.name());
    ASSERT_TRUE(tiff.ok()) << tiff.error().describe();
    EXPECT_EQ(tiff->size(), info.tiff_bytes());
    EXPECT_EQ(pmd::protocol::crc32c(*tiff), info.tiff_crc32c());
    EXPECT_TRUE(*tiff == stored) << "TIFF bytes differ from " << file;

    auto values = op->fetch_map(post->id(), info.name());
    ASSERT_TRUE(values.ok()) << values.error().describe();
    EXPECT_EQ(values->unit, info.unit());
    ASSERT_EQ(values->grid.nx, info.grid().nx());
    ASSERT_EQ(values->grid.ny, info.grid().ny());
    EXPECT_EQ(values->grid.x0_mm, info.grid().x0_mm());
    EXPECT_EQ(values->grid.dy_mm, info.grid().dy_mm());
    const pmd::Grid g{values->grid.x0_mm, values->grid.y0_mm, values->grid.dx_mm, values->grid.dy_mm,
                      static_cast<int>(values->grid.nx), static_cast<int>(values->grid.ny)};
    auto read = pmd::read_map_tiff(file, g);
    ASSERT_TRUE(read.ok()) << read.error().message();
    ASSERT_EQ(read->v.size(), values->values.size());
    std::size_t differ = 0, valid = 0;
    for (std::size_t k = 0; k < read->v.size(); ++k) {
      const float a = static_cast<float>(read->v[k]), b = values->values[k];
      if (std::isnan(a) && std::isnan(b)) continue;
      ++valid;
      if (std::memcmp(&a, &b, 4) != 0) ++differ;
    }
    EXPECT_EQ(differ, 0u);
    EXPECT_GT(valid, read->v.size() / 2);
  }

  // A fetch stopped after its first chunk resumes from its offset; the
  // reassembled object passes the object CRC and equals the file.
  pmd::Transfer t;
  pmd::FetchOptions once;
  int chunks = 0;
  once.on_chunk = [&](std::uint64_t, std::uint64_t) { return ++chunks < 1; };
  auto stopped = op->fetch_map_into(post->id(), "stress_mean", t, once);
  ASSERT_FALSE(stopped.ok());
  EXPECT_EQ(stopped.error().grpc_code, 1);  // CANCELLED by the caller
  EXPECT_EQ(t.data.size(), 256u * 1024u);
  EXPECT_TRUE(t.started);
  EXPECT_FALSE(t.complete);
  std::vector<std::uint64_t> offsets;
  pmd::FetchOptions rest;
  rest.on_chunk = [&](std::uint64_t held, std::uint64_t) {
    offsets.push_back(held);
    return true;
  };
  auto resumed = op->fetch_map_into(post->id(), "stress_mean", t, rest);
  ASSERT_TRUE(resumed.ok()) << resumed.error().describe();
  EXPECT_TRUE(t.complete);
  ASSERT_FALSE(offsets.empty());
  EXPECT_EQ(offsets.front(), 2u * 256u * 1024u);  // the resumed stream's first chunk followed the held one
  EXPECT_EQ(pmd::protocol::crc32c(t.data), t.object_crc32c);
  EXPECT_TRUE(t.data == read_bytes(dir / "stress" / "stress_mean.tif"));

  // Refusals, each with what a client needs to tell it.
  auto no_map = viewer->fetch_map(post->id(), "no_such_map");
  ASSERT_FALSE(no_map.ok());
  EXPECT_EQ(no_map.error().grpc_code, 5);
  EXPECT_EQ(no_map.error().field, "map");
  EXPECT_NE(no_map.error().describe().find("no_such_map"), std::string::npos);
  auto no_id = viewer->get(999999);
  ASSERT_FALSE(no_id.ok());
  EXPECT_EQ(no_id.error().fault_code, 407u);
  pmd::StartOptions no_wafer;
  auto bad_wafer = op->start(no_wafer);
  ASSERT_FALSE(bad_wafer.ok());
  EXPECT_EQ(bad_wafer.error().fault_code, 403u);
  EXPECT_EQ(bad_wafer.error().field, "wafer_id");

  auto st = viewer->status();
  ASSERT_TRUE(st.ok());
  EXPECT_GE(st->results_since_start(), 2u);
  auto aborted = op->abort();
  ASSERT_TRUE(aborted.ok());
  EXPECT_FALSE(aborted->was_running());
  auto reset = op->reset_error();
  ASSERT_TRUE(reset.ok());

  // Events: the first is the current state.
  auto ev = viewer->watch_events([&](const pmd::v1::Event& e) {
    EXPECT_EQ(e.type(), pmd::v1::EVENT_TYPE_STATE);
    return false;
  });
  EXPECT_TRUE(ev.ok());
  EXPECT_TRUE(pmdd.stop()) << "pmdd did not end on SIGTERM\n" << pmdd.log();
}

TEST(SdkLive, RefusesAWrongTokenAndTellsAMissingDaemon) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  pmd::ConnectOptions o;
  o.target = pmdd.target();
  o.token = "not-a-token-of-this-pmdd";
  auto c = pmd::Client::connect(o);  // GetInfo is public
  ASSERT_TRUE(c.ok()) << c.error().describe();
  auto s = (*c)->status();
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().grpc_code, 16);  // UNAUTHENTICATED
  EXPECT_TRUE(s.error().auth_failed());
  EXPECT_FALSE(s.error().connection_lost());

  o.token.clear();
  o.role = "superuser";
  auto bad_role = pmd::Client::connect(o);
  ASSERT_FALSE(bad_role.ok());
  EXPECT_EQ(bad_role.error().field, "role");
  o.role.clear();
  o.tokens_file = "/nonexistent/tokens";
  auto no_file = pmd::Client::connect(o);
  ASSERT_FALSE(no_file.ok());
  EXPECT_EQ(no_file.error().field, "tokens_file");

  EXPECT_TRUE(pmdd.stop());
  pmd::ConnectOptions gone;
  gone.target = pmdd.target();
  gone.connect_timeout = std::chrono::milliseconds(500);
  auto none = pmd::Client::connect(gone);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.error().grpc_code, 14);
  EXPECT_TRUE(none.error().connection_lost());
  EXPECT_NE(none.error().describe().find("cannot connect"), std::string::npos) << none.error().describe();
}

// pmdd killed while a client watches a measurement: the watch gives up
// with UNAVAILABLE once the daemon has not answered again within the
// reconnect timeout, instead of waiting for ever (pmdctl measure --wait
// hung so).
TEST(SdkLive, AWatchWhosePmddDiedGivesUpAfterTheReconnectTimeout) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  pmd::ConnectOptions o;
  o.target = pmdd.target();
  o.reconnect_timeout = std::chrono::milliseconds(2000);
  auto c = pmd::Client::connect(o);
  ASSERT_TRUE(c.ok()) << c.error().describe();
  pmd::StartOptions s;
  s.wafer_id = "sim-300-200";
  auto m = (*c)->start(s);
  ASSERT_TRUE(m.ok()) << m.error().describe();
  bool first = true;
  std::chrono::steady_clock::time_point killed;
  auto done = (*c)->watch(m->id(), [&](const pmd::v1::MeasurementProgress&) {
    if (first) {
      first = false;
      pmdd.kill();
      killed = std::chrono::steady_clock::now();
    }
    return true;
  });
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  ASSERT_FALSE(done.ok());
  EXPECT_EQ(done.error().grpc_code, 14) << done.error().describe();  // UNAVAILABLE
  EXPECT_NE(done.error().message.find("did not answer again"), std::string::npos) << done.error().describe();
  EXPECT_LT(waited, 10.0) << "the 2 s reconnect timeout, a first retry's back-off and the lost stream";
  EXPECT_GT(waited, 1.9);
}

}  // namespace
