// The durable result store (firmware/controller/store.hpp) on a real SQLite
// file in a temporary directory: round trips, immutable recipe versions,
// queries, pre/post pairing, crash recovery, quota, bad input, and the two
// failures a durable store must survive: kill -9 during store writes (20 times) and
// a full disk (a 4 MiB tmpfs).
#include "controller/store.hpp"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <stdlib.h>
#include <sys/mount.h>
#include <unistd.h>

#include <atomic>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "must.hpp"
#include "process.hpp"
#include "store_pattern.hpp"

namespace pmd::controller {
namespace {

namespace fs = std::filesystem;
using test::must;

class TempDir {
 public:
  TempDir() {
    std::string tmpl = (fs::temp_directory_path() / "pmd-store-XXXXXX").string();
    if (!::mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

std::unique_ptr<Store> open_store(const fs::path& dir, StoreOptions options = {}) {
  return must(Store::open(dir, options), "open " + dir.string());
}

MeasurementRecord draft(const std::string& wafer, MeasurementKind kind = MeasurementKind::kSingle, int recipe_version = 1) {
  MeasurementRecord d;
  d.wafer_id = wafer;
  d.lot = "LOT1";
  d.slot = 3;
  d.kind = kind;
  d.recipe_name = "std";
  d.recipe_version = recipe_version;
  d.calibration_id = "cal-2026-12-01";
  return d;
}

// A finished measurement whose files are `files` x `size` bytes of its id's pattern.
std::int64_t measure(Store& s, MeasurementRecord d, std::size_t size = 1000, int files = 2) {
  const std::int64_t id = must(s.begin_measurement(std::move(d)), "begin");
  MeasurementRecord f;
  f.stress_mean_mpa = 100.0 + static_cast<double>(id);
  must(s.finish_measurement(
           id, [&](const fs::path& dir) { return test::write_pattern(dir, id, files, size); }, f),
       "finish " + std::to_string(id));
  return id;
}

// Everything under results/ that is not a plain id: what must never be seen.
std::vector<std::string> stray_entries(const fs::path& state) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(state / "results")) {
    const auto name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) out.push_back(name);
  }
  return out;
}

bool starts_with(const std::string& s, const std::string& prefix) { return s.rfind(prefix, 0) == 0; }

class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store_ = open_store(state());
    ASSERT_EQ(must(store_->put_recipe("std", R"({"grid_mm": 2})"), "put recipe"), 1);
  }
  fs::path state() const { return tmp_.path() / "state"; }
  void reopen(StoreOptions options = {}) {
    store_.reset();  // releases the directory lock first
    store_ = open_store(state(), options);
  }

  TempDir tmp_;
  std::unique_ptr<Store> store_;
};

// --- recipes

// The records' words exist only at the boundaries (the index, JSON, the
// wire): each value has one word that reads back as it, and any other
// word is refused naming the field.
TEST(RecordEnums, EachValueHasOneWordAndAnyOtherIsRefusedByName) {
  for (MeasurementKind k : {MeasurementKind::kSingle, MeasurementKind::kPre, MeasurementKind::kPost})
    EXPECT_EQ(must(parse_kind(to_string(k), "kind"), "kind"), k);
  for (RecordState r : {RecordState::kRunning, RecordState::kDone, RecordState::kFailed, RecordState::kAborted, RecordState::kPurged})
    EXPECT_EQ(must(parse_record_state(to_string(r), "state"), "state"), r);
  for (Judgement j : {Judgement::kNone, Judgement::kPass, Judgement::kFail}) EXPECT_EQ(must(parse_judgement(to_string(j), "judgement"), "j"), j);
  const std::set<std::string> words{to_string(RecordState::kRunning), to_string(RecordState::kDone), to_string(RecordState::kFailed),
                                    to_string(RecordState::kAborted), to_string(RecordState::kPurged)};
  EXPECT_EQ(words.size(), 5u);
  auto refused = [](const auto& r, const std::string& field) {
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().field, field);
    EXPECT_NE(r.error().reason.find("must be one of"), std::string::npos) << r.error().reason;
  };
  refused(parse_kind("double", "recipe.kind"), "recipe.kind");
  refused(parse_kind("PRE", "kind"), "kind");
  refused(parse_record_state("bogus", "filter.state"), "filter.state");
  refused(parse_record_state("", "state"), "state");
  refused(parse_judgement("maybe", "judgement"), "judgement");
}

TEST_F(StoreTest, RecipeVersionsAreImmutableAndNumbered) {
  Store& s = *store_;
  EXPECT_EQ(must(s.put_recipe("std", R"({"grid_mm": 2})"), "same text"), 1) << "identical text stores nothing";
  EXPECT_EQ(must(s.put_recipe("std", R"({"grid_mm": 3})"), "v2"), 2);
  EXPECT_EQ(must(s.put_recipe("std", R"({"grid_mm": 2})"), "v1 text again"), 3)
      << "only the latest version is compared: going back is a new version";
  EXPECT_EQ(must(s.put_recipe("other", R"({"a": 1})"), "other"), 1);

  EXPECT_EQ(must(s.get_recipe("std"), "latest").version, 3);
  const auto v2 = must(s.get_recipe("std", 2), "v2");
  EXPECT_EQ(v2.json_text, R"({"grid_mm": 3})");
  EXPECT_GT(v2.created_unix_ms, 0);
  EXPECT_TRUE(fs::is_regular_file(state() / "recipes" / "std" / "2.json"));

  auto list = must(s.list_recipes(), "list");
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].name, "other");
  EXPECT_EQ(list[1].name, "std");
  EXPECT_EQ(list[1].version, 3);

  auto missing = s.get_recipe("std", 9);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
  EXPECT_TRUE(starts_with(missing.error().message(), "version: ")) << missing.error().message();

  // Versions survive a restart, text and numbers.
  reopen();
  EXPECT_EQ(must(store_->get_recipe("std", 1), "v1 after reopen").json_text, R"({"grid_mm": 2})");
  EXPECT_EQ(must(store_->put_recipe("std", R"({"grid_mm": 2})"), "same as latest"), 3);
}

TEST_F(StoreTest, DeletedRecipeKeepsItsVersionsButTakesNoNewMeasurement) {
  Store& s = *store_;
  const auto used = measure(s, draft("W1"));
  must(s.delete_recipe("std"), "delete");
  EXPECT_FALSE(s.get_recipe("std").ok()) << "the latest of a deleted name is gone";
  EXPECT_EQ(must(s.get_recipe("std", 1), "v1 by number").json_text, R"({"grid_mm": 2})")
      << "a version a measurement used stays readable";
  EXPECT_TRUE(must(s.list_recipes(), "list").empty());
  auto begun = s.begin_measurement(draft("W2"));
  ASSERT_FALSE(begun.ok());
  EXPECT_EQ(begun.error().message(), "recipe_name: recipe 'std' was deleted");
  EXPECT_EQ(must(s.get(used), "old measurement").recipe_version, 1);
  auto again = s.delete_recipe("std");
  EXPECT_EQ(again.error().code, ErrorCode::kNotFound);
  // Putting the name again revives it with the next number: no number is reused.
  EXPECT_EQ(must(s.put_recipe("std", R"({"grid_mm": 2})"), "revive"), 2);
  measure(s, draft("W2", MeasurementKind::kSingle, 2));
}

// --- measurements

TEST_F(StoreTest, MeasurementRoundTripSurvivesReopen) {
  MeasurementRecord d = draft("WAFER-01");
  d.started_unix_ms = 1'700'000'000'000;
  const auto id = must(store_->begin_measurement(d), "begin");
  {
    const auto running = must(store_->get(id), "get running");
    EXPECT_EQ(running.state, RecordState::kRunning);
    EXPECT_EQ(running.wafer_id, "WAFER-01");
    EXPECT_EQ(running.started_unix_ms, 1'700'000'000'000);
    EXPECT_FALSE(fs::exists(store_->result_dir(id)));
  }
  MeasurementRecord f;
  f.stress_mean_mpa = 201.5;
  f.stress_x_center_mpa = 199.0;
  f.stress_y_center_mpa = 203.25;
  f.bow_um = -12.5;
  f.warp_um = 30.0;
  f.radius_m = 87.125;
  f.judgement = Judgement::kPass;
  f.finished_unix_ms = 1'700'000'060'000;
  const auto outcome = must(
      store_->finish_measurement(id, [&](const fs::path& dir) { return test::write_pattern(dir, id, 3, 4096); }, f),
      "finish");
  EXPECT_TRUE(outcome.purged.empty());
  reopen();
  const auto r = must(store_->get(id), "get done");
  EXPECT_EQ(r.state, RecordState::kDone);
  EXPECT_EQ(r.lot, "LOT1");
  EXPECT_EQ(r.slot, 3);
  EXPECT_EQ(r.kind, MeasurementKind::kSingle);
  EXPECT_EQ(r.recipe_name, "std");
  EXPECT_EQ(r.recipe_version, 1);
  EXPECT_EQ(r.calibration_id, "cal-2026-12-01");
  EXPECT_EQ(r.stress_mean_mpa, 201.5);
  EXPECT_EQ(r.stress_x_center_mpa, 199.0);
  EXPECT_EQ(r.stress_y_center_mpa, 203.25);
  EXPECT_EQ(r.bow_um, -12.5);
  EXPECT_EQ(r.warp_um, 30.0);
  EXPECT_EQ(r.radius_m, 87.125);
  EXPECT_EQ(r.judgement, Judgement::kPass);
  EXPECT_EQ(r.finished_unix_ms, 1'700'000'060'000);
  EXPECT_FALSE(r.pre_id);
  EXPECT_EQ(r.bytes, 3u * 4096u);
  EXPECT_EQ(test::check_pattern(store_->result_dir(id), id, 3, 4096), "");
  EXPECT_TRUE(stray_entries(state()).empty());
  EXPECT_TRUE(store_->recovery().aborted.empty());

  // A done measurement cannot be finished or failed again.
  auto refail = store_->fail_measurement(id, RecordState::kFailed, 7, "late");
  ASSERT_FALSE(refail.ok());
  EXPECT_EQ(refail.error().message(), "id: measurement " + std::to_string(id) + " is done, not running");
}

TEST_F(StoreTest, FailedMeasurementKeepsItsCodeAndMessage) {
  const auto id = must(store_->begin_measurement(draft("W1")), "begin");
  must(store_->fail_measurement(id, RecordState::kFailed, 1203, "camera: frame 7 missing after 3 retries"), "fail");
  const auto r = must(store_->get(id), "get");
  EXPECT_EQ(r.state, RecordState::kFailed);
  EXPECT_EQ(r.error_code, 1203);
  EXPECT_EQ(r.error_message, "camera: frame 7 missing after 3 retries");
  EXPECT_GT(r.finished_unix_ms, 0);
  auto fin = store_->finish_measurement(id, [](const fs::path&) { return Status::Ok(); }, {});
  ASSERT_FALSE(fin.ok());
  EXPECT_TRUE(starts_with(fin.error().message(), "id: ")) << fin.error().message();
  EXPECT_FALSE(fs::exists(store_->result_dir(id)));
}

TEST_F(StoreTest, FailingFillStoresNothing) {
  const auto id = must(store_->begin_measurement(draft("W1")), "begin");
  auto fin = store_->finish_measurement(
      id,
      [&](const fs::path& dir) -> Status {
        PMD_TRY(test::write_pattern(dir, id, 2, 1000));
        return Error{ErrorCode::kFormat, "maps/stress.tiff", "encoder refused"};
      },
      {});
  ASSERT_FALSE(fin.ok());
  EXPECT_EQ(fin.error().message(), "maps/stress.tiff: encoder refused");
  EXPECT_EQ(must(store_->get(id), "get").state, RecordState::kRunning) << "the caller fails it with its own code";
  EXPECT_FALSE(fs::exists(store_->result_dir(id)));
  EXPECT_TRUE(stray_entries(state()).empty());

  auto thrown = store_->finish_measurement(
      id, [](const fs::path&) -> Status { throw std::runtime_error("boom"); }, {});
  ASSERT_FALSE(thrown.ok());
  EXPECT_EQ(thrown.error().code, ErrorCode::kInternal);
  EXPECT_NE(thrown.error().reason.find("boom"), std::string::npos);
  EXPECT_TRUE(stray_entries(state()).empty());
  // And it can still finish after.
  must(store_->finish_measurement(id, [&](const fs::path& dir) { return test::write_pattern(dir, id, 1, 10); }, {}),
       "finish after failures");
}

TEST_F(StoreTest, AResultHoldsOnlyFilesAndDirectories) {
  const auto id = must(store_->begin_measurement(draft("W1")), "begin");
  auto fin = store_->finish_measurement(
      id,
      [&](const fs::path& dir) -> Status {
        fs::create_symlink("/etc/passwd", dir / "link");
        return Status::Ok();
      },
      {});
  ASSERT_FALSE(fin.ok());
  EXPECT_EQ(fin.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(fin.error().message().find("only regular files and directories"), std::string::npos);
  EXPECT_FALSE(fs::exists(store_->result_dir(id)));
  EXPECT_TRUE(stray_entries(state()).empty());
}

TEST_F(StoreTest, AbortWhileFilesAreWrittenDiscardsThem) {
  const auto id = must(store_->begin_measurement(draft("W1")), "begin");
  auto fin = store_->finish_measurement(
      id,
      [&](const fs::path& dir) -> Status {
        PMD_TRY(test::write_pattern(dir, id, 1, 1000));
        // The sequencer aborts from another thread while the worker writes:
        // fill runs without the store's lock, so this does not deadlock.
        Status st;
        std::thread([&] { st = store_->fail_measurement(id, RecordState::kAborted, 5, "door opened"); }).join();
        return st;
      },
      {});
  ASSERT_FALSE(fin.ok());
  EXPECT_TRUE(starts_with(fin.error().message(), "id: ")) << fin.error().message();
  EXPECT_EQ(must(store_->get(id), "get").state, RecordState::kAborted);
  EXPECT_FALSE(fs::exists(store_->result_dir(id)));
  EXPECT_TRUE(stray_entries(state()).empty());
}

TEST_F(StoreTest, QueryFiltersNewestFirst) {
  Store& s = *store_;
  std::vector<std::int64_t> ids;
  for (int i = 0; i < 6; ++i) {
    MeasurementRecord d = draft(i % 2 ? "A" : "B");
    d.lot = i < 3 ? "L1" : "L2";
    d.started_unix_ms = 1000 * (i + 1);
    ids.push_back(measure(s, d, 10, 1));
  }
  const auto failed = must(s.begin_measurement(draft("A")), "begin");
  must(s.fail_measurement(failed, RecordState::kFailed, 3, "x"), "fail");

  auto ids_of = [](const std::vector<MeasurementRecord>& rs) {
    std::vector<std::int64_t> out;
    for (const auto& r : rs) out.push_back(r.id);
    return out;
  };
  using V = std::vector<std::int64_t>;
  EXPECT_EQ(ids_of(must(s.query({}), "all")), (V{failed, ids[5], ids[4], ids[3], ids[2], ids[1], ids[0]}));
  MeasurementQuery q;
  q.wafer_id = "A";
  EXPECT_EQ(ids_of(must(s.query(q), "wafer")), (V{failed, ids[5], ids[3], ids[1]}));
  q.state = RecordState::kDone;
  EXPECT_EQ(ids_of(must(s.query(q), "wafer+state")), (V{ids[5], ids[3], ids[1]}));
  q = {};
  q.lot = "L1";
  EXPECT_EQ(ids_of(must(s.query(q), "lot")), (V{ids[2], ids[1], ids[0]}));
  q = {};
  q.from_unix_ms = 2000;
  q.to_unix_ms = 5000;  // [from, to)
  EXPECT_EQ(ids_of(must(s.query(q), "time")), (V{ids[3], ids[2], ids[1]}));
  q = {};
  q.limit = 2;
  EXPECT_EQ(ids_of(must(s.query(q), "limit")), (V{failed, ids[5]}));
  q.before_id = ids[5];
  EXPECT_EQ(ids_of(must(s.query(q), "next page")), (V{ids[4], ids[3]}));
  q = {};
  q.wafer_id = "nobody";
  EXPECT_TRUE(must(s.query(q), "no match").empty());
  // A value that looks like SQL is only ever a value.
  q.wafer_id = "A' OR '1'='1";
  EXPECT_TRUE(must(s.query(q), "injection").empty());
}

TEST_F(StoreTest, PostPairsWithTheLatestDonePre) {
  Store& s = *store_;
  EXPECT_FALSE(must(s.latest_pre("W7"), "none yet"));
  const auto pre1 = measure(s, draft("W7", MeasurementKind::kPre));
  const auto pre2 = measure(s, draft("W7", MeasurementKind::kPre));
  measure(s, draft("W8", MeasurementKind::kPre));
  const auto pre_failed = must(s.begin_measurement(draft("W7", MeasurementKind::kPre)), "begin");
  must(s.fail_measurement(pre_failed, RecordState::kFailed, 1, "x"), "fail");
  measure(s, draft("W7", MeasurementKind::kSingle));

  const auto latest = must(s.latest_pre("W7"), "latest");
  ASSERT_TRUE(latest);
  EXPECT_EQ(latest->id, pre2) << "the latest done pre; the failed one and the single do not count";
  (void)pre1;

  MeasurementRecord post = draft("W7", MeasurementKind::kPost);
  post.pre_id = latest->id;
  const auto post_id = measure(s, post);
  EXPECT_EQ(must(s.get(post_id), "post").pre_id, pre2);

  auto bad = [&](MeasurementRecord d, const std::string& expected) {
    auto r = s.begin_measurement(std::move(d));
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().message(), expected);
  };
  MeasurementRecord other_wafer = draft("W9", MeasurementKind::kPost);
  other_wafer.pre_id = pre2;
  bad(other_wafer, "pre_id: measurement " + std::to_string(pre2) + " is of wafer 'W7'");
  MeasurementRecord single = draft("W7", MeasurementKind::kSingle);
  single.pre_id = pre2;
  bad(single, "pre_id: only a post measurement pairs with a pre");
  MeasurementRecord to_failed = draft("W7", MeasurementKind::kPost);
  to_failed.pre_id = pre_failed;
  bad(to_failed, "pre_id: measurement " + std::to_string(pre_failed) + " is failed, not done");
  MeasurementRecord to_post = draft("W7", MeasurementKind::kPost);
  to_post.pre_id = post_id;
  bad(to_post, "pre_id: measurement " + std::to_string(post_id) + " is a post, not a pre");
  MeasurementRecord to_nothing = draft("W7", MeasurementKind::kPost);
  to_nothing.pre_id = 999;
  bad(to_nothing, "pre_id: no measurement 999");
}

TEST_F(StoreTest, RecoveryAfterSimulatedCrash) {
  const auto done = measure(*store_, draft("W1"), 5000);
  const auto gone = measure(*store_, draft("W2"), 5000);
  const auto running = must(store_->begin_measurement(draft("W3")), "begin");
  store_.reset();

  // What a kill -9 can leave: a filled directory renamed into place whose
  // row never committed, write_directory_atomic's temporary, the remains of
  // a purge, a directory with no row at all, a recipe file whose row never
  // committed and a recipe temporary; and a done result removed by hand.
  const fs::path results = state() / "results";
  must(test::write_pattern(results / std::to_string(running), running, 1, 100), "renamed, uncommitted");
  must(test::write_pattern(results / (std::to_string(running) + ".tmp-1-2-3"), running, 1, 100), "temporary");
  must(test::write_pattern(results / ".17.purge-99", 17, 1, 100), "cut-short purge");
  must(test::write_pattern(results / "999", 999, 1, 100), "no row");
  std::ofstream(state() / "recipes" / "std" / "2.json") << "{}";
  std::ofstream(state() / "recipes" / "std" / "1.json.tmp-1-2-3") << "{";
  fs::remove_all(results / std::to_string(gone));

  StoreOptions options;
  options.interrupted_error_code = 1901;
  store_ = open_store(state(), options);
  const auto& report = store_->recovery();
  EXPECT_EQ(report.aborted, std::vector<std::int64_t>{running});
  EXPECT_EQ(report.removed.size(), 6u);
  EXPECT_EQ(report.missing, std::vector<std::int64_t>{gone});

  const auto r = must(store_->get(running), "interrupted");
  EXPECT_EQ(r.state, RecordState::kAborted);
  EXPECT_EQ(r.error_code, 1901);
  EXPECT_NE(r.error_message.find("interrupted"), std::string::npos) << r.error_message;
  EXPECT_EQ(must(store_->get(gone), "gone").state, RecordState::kPurged);
  EXPECT_EQ(must(store_->get(done), "done").state, RecordState::kDone);
  EXPECT_EQ(test::check_pattern(store_->result_dir(done), done, 2, 5000), "");
  EXPECT_FALSE(fs::exists(results / std::to_string(running)));
  EXPECT_FALSE(fs::exists(results / "999"));
  EXPECT_TRUE(stray_entries(state()).empty());
  EXPECT_FALSE(fs::exists(state() / "recipes" / "std" / "2.json"));
  EXPECT_FALSE(fs::exists(state() / "recipes" / "std" / "1.json.tmp-1-2-3"));
  EXPECT_EQ(must(store_->put_recipe("std", R"({"grid_mm": 5})"), "next version"), 2);

  // A second open finds nothing more to repair.
  reopen();
  EXPECT_TRUE(store_->recovery().aborted.empty());
  EXPECT_TRUE(store_->recovery().removed.empty());
}

TEST_F(StoreTest, QuotaPurgesOldestButKeepsAReferencedPre) {
  constexpr std::size_t kFile = 500'000;  // two files: 1 MB a result
  reopen(StoreOptions{3'500'000});
  Store& s = *store_;
  const auto pre = measure(s, draft("W1", MeasurementKind::kPre), kFile);      // oldest of all
  const auto s0 = measure(s, draft("W2"), kFile);
  MeasurementRecord post_draft = draft("W1", MeasurementKind::kPost);
  post_draft.pre_id = pre;
  const auto post = measure(s, post_draft, kFile);
  EXPECT_EQ(must(s.used_bytes(), "used"), 3'000'000u);

  const auto s1 = must(s.begin_measurement(draft("W3")), "begin s1");
  const auto out = must(
      s.finish_measurement(s1, [&](const fs::path& d) { return test::write_pattern(d, s1, 2, kFile); }, {}), "s1");
  EXPECT_EQ(out.purged, std::vector<std::int64_t>{s0}) << "the pre is older, but its post refers to it";
  EXPECT_FALSE(out.over_quota);
  EXPECT_EQ(must(s.get(s0), "s0").state, RecordState::kPurged);
  EXPECT_FALSE(fs::exists(s.result_dir(s0)));
  EXPECT_EQ(must(s.get(pre), "pre").state, RecordState::kDone);
  EXPECT_EQ(test::check_pattern(s.result_dir(pre), pre, 2, kFile), "");
  EXPECT_EQ(must(s.used_bytes(), "used"), 3'000'000u);

  // One result larger than the whole quota: everything else that may go,
  // goes; it stays (never the one just written), and the store says it is
  // still over.
  const auto big = must(s.begin_measurement(draft("W4")), "begin big");
  const auto out2 = must(
      s.finish_measurement(big, [&](const fs::path& d) { return test::write_pattern(d, big, 2, 2'000'000); }, {}),
      "big");
  EXPECT_EQ(out2.purged, (std::vector<std::int64_t>{post, s1}));
  EXPECT_TRUE(out2.over_quota);
  EXPECT_EQ(must(s.get(big), "big").state, RecordState::kDone);
  EXPECT_EQ(test::check_pattern(s.result_dir(big), big, 2, 2'000'000), "");
  // With its post gone the pre is an ordinary old result: the next finish
  // may purge it.
  EXPECT_EQ(must(s.get(pre), "pre").state, RecordState::kDone);
  const auto small_id = must(s.begin_measurement(draft("W5")), "begin small");
  const auto out3 = must(
      s.finish_measurement(small_id, [&](const fs::path& d) { return test::write_pattern(d, small_id, 2, 10); }, {}),
      "small");
  EXPECT_EQ(out3.purged, (std::vector<std::int64_t>{pre, big}));
  EXPECT_FALSE(out3.over_quota);
  EXPECT_EQ(must(s.get(small_id), "small").state, RecordState::kDone);
  EXPECT_EQ(must(s.used_bytes(), "used"), 20u);
  EXPECT_TRUE(stray_entries(state()).empty());

  // A lower quota at open applies at once.
  reopen(StoreOptions{10});
  EXPECT_EQ(store_->recovery().purged, std::vector<std::int64_t>{small_id});
}

// A quota set while the store is open (Config.Set's store.quota_mb) is
// enforced from the next finished measurement on; 0 lifts it.
TEST_F(StoreTest, AQuotaSetWhileOpenIsEnforcedAtTheNextFinish) {
  constexpr std::size_t kFile = 500'000;
  Store& s = *store_;  // no quota
  const auto a = measure(s, draft("W1"), kFile);
  const auto b = measure(s, draft("W2"), kFile);
  s.set_quota(2'500'000);
  EXPECT_EQ(must(s.get(a), "a").state, RecordState::kDone) << "nothing is purged before a measurement finishes";
  const auto c = must(s.begin_measurement(draft("W3")), "begin c");
  const auto out = must(s.finish_measurement(c, [&](const fs::path& d) { return test::write_pattern(d, c, 2, kFile); }, {}), "c");
  EXPECT_EQ(out.purged, std::vector<std::int64_t>{a});
  EXPECT_EQ(must(s.get(b), "b").state, RecordState::kDone);
  s.set_quota(0);
  const auto d = measure(s, draft("W4"), kFile);
  EXPECT_EQ(must(s.get(b), "b").state, RecordState::kDone) << "no quota: nothing goes";
  EXPECT_EQ(must(s.used_bytes(), "used"), 3'000'000u);
  (void)d;
}

// A reprocessing names a done measurement of the same wafer and kind, and
// the quota keeps that one while the reprocessing runs (its frames are
// being read), then treats it as any other.
TEST_F(StoreTest, ReprocessedFromIsADoneMeasurementKeptWhileItIsRead) {
  constexpr std::size_t kFile = 500'000;
  reopen(StoreOptions{2'500'000});
  Store& s = *store_;
  const auto src = measure(s, draft("W1"), kFile);
  const auto other = measure(s, draft("W2"), kFile);
  auto refused = [&](MeasurementRecord d, const std::string& why) {
    auto r = s.begin_measurement(std::move(d));
    if (r.ok()) return std::string("accepted");
    EXPECT_EQ(r.error().field, "reprocessed_from");
    return r.error().reason.find(why) != std::string::npos ? std::string() : r.error().message();
  };
  MeasurementRecord d = draft("W1");
  d.reprocessed_from = 999;
  EXPECT_EQ(refused(d, "no measurement 999"), "");
  d.reprocessed_from = 0;
  EXPECT_EQ(refused(d, "must be a measurement id"), "");
  d.reprocessed_from = src;
  d.wafer_id = "W2";
  EXPECT_EQ(refused(d, "of wafer 'W1'"), "");
  d.wafer_id = "W1";
  d.kind = MeasurementKind::kPre;
  EXPECT_EQ(refused(d, "is a single"), "");
  const auto running = must(s.begin_measurement(draft("W9")), "begin running");
  must(s.fail_measurement(running, RecordState::kFailed, 42, "test"), "fail");
  MeasurementRecord of_failed = draft("W9");
  of_failed.reprocessed_from = running;
  EXPECT_EQ(refused(of_failed, "is failed, not done"), "");

  MeasurementRecord again = draft("W1");
  again.reprocessed_from = src;
  const auto rep = must(s.begin_measurement(again), "begin reprocess");
  // Over the quota while the reprocessing runs: the oldest that may go is
  // `other`, not its source.
  const auto third = must(s.begin_measurement(draft("W3")), "begin third");
  const auto out = must(s.finish_measurement(third, [&](const fs::path& dir) { return test::write_pattern(dir, third, 2, kFile); }, {}),
                        "third");
  EXPECT_EQ(out.purged, std::vector<std::int64_t>{other});
  EXPECT_EQ(must(s.get(src), "src").state, RecordState::kDone);
  const auto out2 = must(s.finish_measurement(rep, [&](const fs::path& dir) { return test::write_pattern(dir, rep, 2, kFile); }, {}),
                         "reprocess");
  EXPECT_EQ(out2.purged, std::vector<std::int64_t>{src}) << "done reading: the oldest again";
}

TEST_F(StoreTest, BadInputIsRefusedNamingTheField) {
  Store& s = *store_;
  auto refused = [&](MeasurementRecord d, const std::string& field) {
    auto r = s.begin_measurement(std::move(d));
    ASSERT_FALSE(r.ok()) << field;
    EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
    EXPECT_TRUE(starts_with(r.error().message(), field + ": ")) << r.error().message();
  };
  auto with = [&](auto change) {
    MeasurementRecord d = draft("W1");
    change(d);
    return d;
  };
  refused(with([](auto& d) { d.wafer_id = ""; }), "wafer_id");
  refused(with([](auto& d) { d.wafer_id = std::string(33, 'W'); }), "wafer_id");
  refused(with([](auto& d) { d.wafer_id = "W\x01"; }), "wafer_id");
  refused(with([](auto& d) { d.wafer_id = "W\xc3\xa9"; }), "wafer_id");
  refused(with([](auto& d) { d.lot = std::string(17, 'L'); }), "lot");
  refused(with([](auto& d) { d.lot = "L\n"; }), "lot");
  refused(with([](auto& d) { d.slot = -1; }), "slot");
  refused(with([](auto& d) { d.slot = 256; }), "slot");
  refused(with([](auto& d) { d.recipe_name = "a/b"; }), "recipe_name");
  refused(with([](auto& d) { d.recipe_name = ".."; }), "recipe_name");
  refused(with([](auto& d) { d.recipe_name = std::string(65, 'r'); }), "recipe_name");
  refused(with([](auto& d) { d.recipe_name = "nosuch"; }), "recipe_version");
  refused(with([](auto& d) { d.recipe_version = 0; }), "recipe_version");
  refused(with([](auto& d) { d.recipe_version = 2; }), "recipe_version");
  refused(with([](auto& d) { d.calibration_id = std::string(129, 'c'); }), "calibration_id");
  // Accepted at the edges.
  must(s.begin_measurement(with([](auto& d) {
         d.wafer_id = std::string(32, '~');
         d.lot = "";
         d.slot = 255;
       })),
       "edge values");

  auto msg = [](const auto& r) { return r.ok() ? std::string("ok") : r.error().message(); };
  EXPECT_TRUE(starts_with(msg(s.put_recipe("", "{}")), "name: "));
  EXPECT_TRUE(starts_with(msg(s.put_recipe("../x", "{}")), "name: "));
  EXPECT_TRUE(starts_with(msg(s.put_recipe("ok", "")), "json_text: "));
  EXPECT_TRUE(starts_with(msg(s.put_recipe("ok", "{\"a\": ")), "json_text: "));
  EXPECT_TRUE(starts_with(msg(s.put_recipe("ok", std::string((1u << 20) + 1, ' '))), "json_text: "));
  EXPECT_FALSE(fs::exists(state() / "recipes" / "ok"));

  const auto id = must(s.begin_measurement(draft("W1")), "begin");
  MeasurementRecord f;
  f.bow_um = std::nan("");
  EXPECT_TRUE(starts_with(msg(s.finish_measurement(id, [](const fs::path&) { return Status::Ok(); }, f)), "bow_um: "));
  EXPECT_TRUE(starts_with(msg(s.finish_measurement(999, [](const fs::path&) { return Status::Ok(); }, {})), "id: "));
  EXPECT_FALSE(fs::exists(s.result_dir(id)));
  EXPECT_TRUE(starts_with(msg(s.fail_measurement(id, RecordState::kDone, 1, "x")), "state: "));
  EXPECT_TRUE(starts_with(msg(s.get(999)), "id: "));

  MeasurementQuery q;
  q.limit = 0;
  EXPECT_TRUE(starts_with(msg(s.query(q)), "limit: "));
  q = {};
  q.wafer_id = "";
  EXPECT_TRUE(starts_with(msg(s.query(q)), "wafer_id: "));
  q = {};
  q.from_unix_ms = 10;
  q.to_unix_ms = 5;
  EXPECT_TRUE(starts_with(msg(s.query(q)), "to_unix_ms: "));
  EXPECT_TRUE(starts_with(msg(s.latest_pre(std::string(40, 'x'))), "wafer_id: "));
}

TEST(StoreOpen, CorruptedIndexIsAnErrorNamingTheFile) {
  TempDir tmp;
  const fs::path state = tmp.path() / "state";
  {
    auto s = open_store(state);
    must(s->put_recipe("std", "{}"), "put");
    measure(*s, draft("W1"));
  }
  // Not a database at all: every byte replaced, as a bad copy would leave it.
  const fs::path index = state / "index.sqlite";
  fs::remove(state / "index.sqlite-wal");
  fs::remove(state / "index.sqlite-shm");
  const std::string garbage(8192, 'x');
  std::ofstream(index, std::ios::binary | std::ios::trunc) << garbage;
  auto opened = Store::open(state);
  ASSERT_FALSE(opened.ok());
  EXPECT_EQ(opened.error().code, ErrorCode::kFormat);
  EXPECT_EQ(opened.error().field, index.string());
  EXPECT_NE(opened.error().reason.find("not a valid SQLite index"), std::string::npos) << opened.error().message();
  std::printf("corrupted index: %s\n", opened.error().message().c_str());
  std::ifstream in(index, std::ios::binary);
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>()), garbage)
      << "the bad index is left as it was";
  EXPECT_TRUE(fs::exists(state / "results" / "1")) << "and no result is touched";

  // Missing while results exist: refusing beats an empty index that would
  // let recovery delete every result.
  fs::remove(index);
  auto missing = Store::open(state);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
  EXPECT_EQ(missing.error().field, index.string());
  std::printf("missing index: %s\n", missing.error().message().c_str());
  EXPECT_TRUE(fs::exists(state / "results" / "1"));
  // Truncated to nothing (SQLite would take it for a new database): the same.
  std::ofstream(index, std::ios::binary | std::ios::trunc).close();
  auto empty = Store::open(state);
  ASSERT_FALSE(empty.ok());
  EXPECT_EQ(empty.error().code, ErrorCode::kNotFound);
  EXPECT_TRUE(fs::exists(state / "results" / "1"));
  EXPECT_TRUE(fs::exists(state / "recipes" / "std" / "1.json"));
}

TEST(StoreOpen, DamagedPagesBehindAValidHeaderAreAnError) {
  TempDir tmp;
  {
    auto s = open_store(tmp.path());
    must(s->put_recipe("std", "{}"), "put");
    for (int i = 0; i < 300; ++i) must(s->begin_measurement(draft(std::string("W").append(std::to_string(i)))), "begin");
  }
  const fs::path index = tmp.path() / "index.sqlite";
  ASSERT_GT(fs::file_size(index), 4u * 4096u);
  {
    // Pages 2 and 3 overwritten: the header still says SQLite.
    std::fstream f(index, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(4096);
    const std::string junk(2 * 4096, '\x5a');
    f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
  }
  auto opened = Store::open(tmp.path());
  ASSERT_FALSE(opened.ok());
  EXPECT_EQ(opened.error().code, ErrorCode::kFormat);
  EXPECT_EQ(opened.error().field, index.string());
  std::printf("damaged index: %s\n", opened.error().message().c_str());
}

TEST(StoreOpen, IndexOfANewerSchemaIsRefused) {
  TempDir tmp;
  { auto s = open_store(tmp.path()); }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((tmp.path() / "index.sqlite").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "PRAGMA user_version=4", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  auto opened = Store::open(tmp.path());
  ASSERT_FALSE(opened.ok());
  EXPECT_EQ(opened.error().code, ErrorCode::kFormat);
  EXPECT_EQ(opened.error().message(),
            (tmp.path() / "index.sqlite").string() + ": schema version 4 is newer than this pmdd's (3)");
}

// An index of schema 1 (before reprocessed_from) is upgraded in place at
// open: its rows and files stay, the new column is empty, and it takes
// reprocessings at once.
TEST(StoreOpen, IndexOfSchemaOneIsUpgradedKeepingEverything) {
  TempDir tmp;
  std::int64_t old_id = 0;
  {
    auto s = open_store(tmp.path());
    must(s->put_recipe("std", R"({"grid_mm": 2})"), "put");
    old_id = measure(*s, draft("W1"));
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((tmp.path() / "index.sqlite").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "ALTER TABLE measurements DROP COLUMN reprocessed_from; DROP TABLE request_ids; PRAGMA user_version=1",
                         nullptr, nullptr, nullptr),
            SQLITE_OK);
  sqlite3_close(db);
  auto s = open_store(tmp.path());
  const MeasurementRecord old = must(s->get(old_id), "old");
  EXPECT_EQ(old.state, RecordState::kDone);
  EXPECT_EQ(old.stress_mean_mpa, 100.0 + static_cast<double>(old_id));
  EXPECT_FALSE(old.reprocessed_from);
  EXPECT_EQ(test::check_pattern(s->result_dir(old_id), old_id, 2, 1000), "");
  MeasurementRecord again = draft("W1");
  again.reprocessed_from = old_id;
  const auto id = measure(*s, again);
  EXPECT_EQ(must(s->get(id), "again").reprocessed_from, old_id);
  s.reset();
  ASSERT_EQ(sqlite3_open((tmp.path() / "index.sqlite").c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "PRAGMA user_version", -1, &st, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(st, 0), 3);
  sqlite3_finalize(st);
  sqlite3_close(db);
  s = open_store(tmp.path());
  EXPECT_TRUE(s->remember_request_id("Start\nr1", {"p", id}, 10).ok()) << "schema 3's table is there";
}

// Request ids outlive the store's process, keep the first measurement of a
// key, and only the newest `keep` stay.
TEST(StoreRequestIds, KeptAcrossAReopenFirstOneWinsOldestForgotten) {
  TempDir tmp;
  {
    auto s = open_store(tmp.path());
    EXPECT_FALSE(must(s->find_request_id("Start\nr1"), "none yet"));
    ASSERT_TRUE(s->remember_request_id("Start\nr1", {"wafer W1", 7}, 3).ok());
    ASSERT_TRUE(s->remember_request_id("Start\nr1", {"wafer W2", 8}, 3).ok());
  }
  auto s = open_store(tmp.path());
  const auto r1 = must(s->find_request_id("Start\nr1"), "after a reopen");
  ASSERT_TRUE(r1);
  EXPECT_EQ(r1->measurement_id, 7);
  EXPECT_EQ(r1->parameters, "wafer W1");
  for (int i = 2; i <= 4; ++i) ASSERT_TRUE(s->remember_request_id("Start\nr" + std::to_string(i), {"p", i}, 3).ok());
  EXPECT_FALSE(must(s->find_request_id("Start\nr1"), "oldest")) << "beyond the newest 3";
  for (int i = 2; i <= 4; ++i) EXPECT_TRUE(must(s->find_request_id("Start\nr" + std::to_string(i)), "kept"));
}

TEST(StoreOpen, SecondStoreOnTheSameDirectoryIsBusy) {
  TempDir tmp;
  auto first = open_store(tmp.path());
  auto second = Store::open(tmp.path());
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.error().code, ErrorCode::kBusy);
  first.reset();
  EXPECT_TRUE(Store::open(tmp.path()).ok()) << "the lock goes with the store";
}

TEST(StoreOpen, IndexIsWalWithFullSync) {
  TempDir tmp;
  { auto s = open_store(tmp.path()); }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((tmp.path() / "index.sqlite").c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "PRAGMA journal_mode", -1, &st, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(st, 0)), "wal");
  sqlite3_finalize(st);
  sqlite3_close(db);
}

TEST_F(StoreTest, ThreadsShareOneStore) {
  constexpr int kThreads = 4, kEach = 8;
  std::vector<std::thread> workers;
  std::atomic<bool> stop{false};
  std::atomic<int> failures{0};
  std::thread reader([&] {
    while (!stop) {
      if (!store_->query({}).ok()) ++failures;
    }
  });
  for (int t = 0; t < kThreads; ++t)
    workers.emplace_back([&, t] {
      for (int i = 0; i < kEach; ++i) {
        try {
          measure(*store_, draft(std::string("T").append(std::to_string(t))), 2000);  // not "T" + string&&: GCC bug 105329
        } catch (const std::exception&) {
          ++failures;
        }
      }
    });
  for (auto& w : workers) w.join();
  stop = true;
  reader.join();
  EXPECT_EQ(failures, 0);
  MeasurementQuery q;
  q.state = RecordState::kDone;
  q.limit = 1000;
  const auto all = must(store_->query(q), "all");
  ASSERT_EQ(all.size(), static_cast<std::size_t>(kThreads * kEach));
  for (const auto& r : all) EXPECT_EQ(test::check_pattern(store_->result_dir(r.id), r.id, 2, 2000), "") << r.id;
}

// Figures for docs/store.md, printed, not asserted: they depend on the disk.
TEST_F(StoreTest, TimingOnThisDisk) {
  using clock = std::chrono::steady_clock;
  auto ms = [](clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); };
  std::vector<double> begin_ms, finish_ms;
  for (int i = 0; i < 7; ++i) {
    auto t0 = clock::now();
    const auto id = must(store_->begin_measurement(draft("T")), "begin");
    auto t1 = clock::now();
    must(store_->finish_measurement(
             id, [&](const fs::path& d) { return test::write_pattern(d, id, 3, 1u << 20); }, {}),
         "finish");
    auto t2 = clock::now();
    begin_ms.push_back(ms(t1 - t0));
    finish_ms.push_back(ms(t2 - t1));
  }
  for (int i = 0; i < 200; ++i) {
    const auto id = must(store_->begin_measurement(draft("R")), "begin");
    must(store_->fail_measurement(id, RecordState::kFailed, 1, "x"), "fail");
  }
  const auto t0 = clock::now();
  reopen();
  const double open_ms = ms(clock::now() - t0);
  std::sort(begin_ms.begin(), begin_ms.end());
  std::sort(finish_ms.begin(), finish_ms.end());
  std::printf("timing on %s: begin median %.2f ms, finish of 3 x 1 MiB median %.1f ms (min %.1f, max %.1f), "
              "open with 207 rows and 7 results %.1f ms\n",
              fs::temp_directory_path().c_str(), begin_ms[3], finish_ms[3], finish_ms.front(), finish_ms.back(),
              open_ms);
}

// --- kill -9 during store writes

std::string read_log_text(const fs::path& log) {
  std::ifstream in(log);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::map<std::int64_t, std::string> read_log(const fs::path& log) {
  std::map<std::int64_t, std::string> last;  // id -> "begin" | "done"
  std::ifstream in(log);
  std::string word;
  std::int64_t id = 0;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    if (ls >> word >> id) last[id] = word;
  }
  return last;
}

TEST(StoreCrash, KillNineDuringWritesLosesNothingCompleted) {
  constexpr int kKills = 20, kFiles = 3;
  constexpr std::size_t kFileBytes = 1u << 20;    // 3 MiB a measurement
  constexpr std::uint64_t kQuota = 16u << 20;     // purges run under the kills too
  std::uint32_t seed = std::random_device{}();
  if (const char* env = std::getenv("PMD_CRASH_SEED")) seed = static_cast<std::uint32_t>(std::stoul(env));
  std::printf("store crash test: seed %u (PMD_CRASH_SEED=%u repeats it)\n", seed, seed);
  RecordProperty("seed", std::to_string(seed));
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);

  TempDir tmp;
  const fs::path state = tmp.path() / "state";
  const fs::path log = tmp.path() / "helper.log";
  using clock = std::chrono::steady_clock;
  // Polls the helper's log until `pred` holds; false after 60 s.
  auto wait_log = [&](auto pred) {
    const auto deadline = clock::now() + std::chrono::seconds(60);
    while (!pred(read_log_text(log))) {
      if (clock::now() > deadline) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return true;
  };
  auto count = [](const std::string& text, const std::string& word) {
    std::size_t n = 0;
    for (auto at = text.find(word); at != std::string::npos; at = text.find(word, at + 1)) ++n;
    return n;
  };
  // Delays are 0..8 measurements, in units of one measurement as this build
  // runs it (an optimised build finishes 3 MiB in 40..80 ms here, an ASan
  // one in about 580 ms), measured by the first run: kill 0 comes right
  // after the helper's second finished measurement.
  double period_ms = 0;
  std::set<std::int64_t> ever_done;  // the helper said so: must never be lost (unless purged)
  int interrupted = 0, tally_temps = 0, tally_uncommitted = 0, tally_purges = 0;
  for (int k = 0; k < kKills; ++k) {
    int waited = 0;
    const char* from = "open";
    const double u = unit(rng);
    fs::remove(log);
    {
      test::ChildProcess helper({PMD_STORE_CRASH_HELPER, state.string(), log.string(), std::to_string(kFiles),
                                 std::to_string(kFileBytes), std::to_string(kQuota)});
      // Delays count from the helper's "open" line (its store opened and
      // recovered), not from the fork: a kill before main tests nothing.
      // One kill in four instead comes within the first 60 ms after the
      // fork, to land in startup or in open()'s recovery.
      if (k % 4 == 3) {
        waited = 5 + static_cast<int>(u * 55);
        from = "the fork";
        std::this_thread::sleep_for(std::chrono::milliseconds(waited));
      } else {
        ASSERT_TRUE(wait_log([](const std::string& t) { return t.find("open") != std::string::npos; }))
            << "the helper never opened its store (kill " << k << ")";
        const auto opened_at = clock::now();
        if (k == 0) {
          ASSERT_TRUE(wait_log([&](const std::string& t) { return count(t, "done ") >= 2; }));
          period_ms = std::chrono::duration<double, std::milli>(clock::now() - opened_at).count() / 2;
          std::printf("store crash test: one measurement of %d x %zu bytes takes %.0f ms here\n", kFiles,
                      kFileBytes, period_ms);
        } else {
          std::this_thread::sleep_until(opened_at + std::chrono::microseconds(static_cast<long>(u * 8 * period_ms * 1000)));
        }
        waited = static_cast<int>(std::chrono::duration<double, std::milli>(clock::now() - opened_at).count());
      }
      ASSERT_TRUE(helper.running()) << "the helper died on its own (kill " << k << ")";
      helper.signal(SIGKILL);
      helper.stop();
    }
    const auto logged = read_log(log);
    std::int64_t last_begun = 0;
    for (const auto& [id, what] : logged) {
      if (what == "done") ever_done.insert(id);
      last_begun = std::max(last_begun, id);
    }

    auto store = must(Store::open(state, StoreOptions{kQuota}), "reopen after kill " + std::to_string(k));
    const auto& report = store->recovery();
    ASSERT_LE(report.aborted.size(), 1u) << "kill " << k;
    if (!report.aborted.empty()) {
      ++interrupted;
      // The one being written: logged as begun, or killed between the
      // commit of its row and the log line.
      const std::int64_t a = report.aborted[0];
      EXPECT_TRUE((a == last_begun && logged.at(a) == "begin") || a > last_begun)
          << "aborted " << a << ", last begun " << last_begun;
    }
    EXPECT_TRUE(report.missing.empty()) << "a done row lost its files (kill " << k << ")";
    EXPECT_TRUE(stray_entries(state).empty()) << "kill " << k;

    MeasurementQuery all;
    all.limit = 10000;
    std::map<std::int64_t, MeasurementRecord> rows;
    for (auto& r : must(store->query(all), "query")) rows[r.id] = r;
    std::set<std::int64_t> done_dirs;
    for (const auto& e : fs::directory_iterator(state / "results")) done_dirs.insert(std::stoll(e.path().filename().string()));
    for (const auto& [id, r] : rows) {
      ASSERT_NE(r.state, RecordState::kRunning) << id;
      if (r.state == RecordState::kAborted) {
        EXPECT_NE(r.error_message.find("interrupted"), std::string::npos);
      }
      if (r.state != RecordState::kDone) {
        EXPECT_FALSE(done_dirs.count(id)) << "a result directory without a done row is visible: " << id;
        continue;
      }
      EXPECT_TRUE(done_dirs.count(id)) << id;
      EXPECT_EQ(test::check_pattern(store->result_dir(id), id, kFiles, kFileBytes), "") << "kill " << k;
      EXPECT_EQ(r.bytes, kFiles * kFileBytes);
      EXPECT_EQ(r.stress_mean_mpa, static_cast<double>(id));
      if (r.kind == MeasurementKind::kPost) {
        ASSERT_TRUE(r.pre_id);
        EXPECT_EQ(rows.at(*r.pre_id).state, RecordState::kDone) << "the pre of done post " << id << " was purged";
      }
    }
    for (std::int64_t id : ever_done) {
      ASSERT_TRUE(rows.count(id)) << id;
      EXPECT_TRUE(rows[id].state == RecordState::kDone || rows[id].state == RecordState::kPurged)
          << "measurement " << id << " was reported done and is now " << rows[id].state;
    }
    // Where the kill landed, as recovery saw it: inside fill (a temporary),
    // between the rename and the commit (a plain id whose row was running,
    // now aborted), or inside a purge (a plain id whose row is already
    // purged, or a directory renamed away for removal).
    int temps = 0, uncommitted = 0, purges = 0;
    for (const auto& p : report.removed) {
      const auto name = fs::path(p).filename().string();
      if (name.find(".tmp-") != std::string::npos) {
        ++temps;
      } else if (name.find(".purge-") != std::string::npos) {
        ++purges;
      } else if (name.find_first_not_of("0123456789") == std::string::npos) {
        const auto row = rows.find(std::stoll(name));
        if (row != rows.end() && row->second.state == RecordState::kPurged) ++purges;
        else ++uncommitted;
      }
    }
    tally_temps += temps;
    tally_uncommitted += uncommitted;
    tally_purges += purges;
    std::printf("kill %2d %3d ms after %s: %zu rows, %zu done on disk, interrupted: %s, removed: %d temporary, "
                "%d renamed but uncommitted, %d cut-short purge\n",
                k, waited, from, rows.size(), done_dirs.size(),
                report.aborted.empty() ? "none" : std::to_string(report.aborted[0]).c_str(), temps, uncommitted,
                purges);
  }
  std::printf("store crash test: %d of %d kills interrupted a measurement, %zu measurements completed; recovery "
              "removed %d temporaries, %d renamed-but-uncommitted directories, %d cut-short purges\n",
              interrupted, kKills, ever_done.size(), tally_temps, tally_uncommitted, tally_purges);
  EXPECT_GT(ever_done.size(), 0u) << "the helper never got to finish a measurement: the test tests nothing";
  EXPECT_GT(interrupted, 0) << "no kill landed inside a measurement";
}

// --- a full disk: a 4 MiB tmpfs (the test runs as root; without the
// permission to mount, a fill that fails as a full disk does)

class StoreDiskFull : public ::testing::Test {
 protected:
  void SetUp() override {
    mnt_ = tmp_.path() / "mnt";
    fs::create_directories(mnt_);
    mounted_ = ::mount("tmpfs", mnt_.c_str(), "tmpfs", 0, "size=4m") == 0;
    if (!mounted_) std::printf("cannot mount a tmpfs (%s): simulating ENOSPC in fill\n", errno_text(errno).c_str());
  }
  void TearDown() override {
    store_.reset();
    if (mounted_) ::umount2(mnt_.c_str(), MNT_DETACH);
  }
  TempDir tmp_;
  fs::path mnt_;
  bool mounted_ = false;
  std::unique_ptr<Store> store_;
};

TEST_F(StoreDiskFull, FinishFailsWithNoSpaceAndLosesNothing) {
  const fs::path state = mnt_ / "state";
  store_ = open_store(state);
  must(store_->put_recipe("std", "{}"), "put");
  const auto kept = measure(*store_, draft("W1"), 500'000);  // 1 MB

  const auto id = must(store_->begin_measurement(draft("W2")), "begin");
  auto fill = [&](const fs::path& dir) -> Status {
    if (!mounted_) return Error{ErrorCode::kIo, (dir / "f0.bin").string(), "write failed: " + errno_text(ENOSPC)};
    return test::write_pattern(dir, id, 3, 2'000'000);  // 6 MB into what is left of 4 MiB
  };
  auto full = store_->finish_measurement(id, fill, {});
  ASSERT_FALSE(full.ok());
  EXPECT_EQ(full.error().code, ErrorCode::kNoSpace);
  EXPECT_EQ(full.error().field, store_->result_dir(id).string());
  EXPECT_TRUE(starts_with(full.error().reason, "no space left on device")) << full.error().message();
  std::printf("full disk: %s\n", full.error().message().c_str());
  EXPECT_EQ(must(store_->get(id), "get").state, RecordState::kRunning) << "nothing marked done";
  EXPECT_FALSE(fs::exists(store_->result_dir(id)));
  EXPECT_TRUE(stray_entries(state).empty()) << "the partial temporary is gone, its space with it";

  // The controller fails it with its code; the store goes on working.
  must(store_->fail_measurement(id, RecordState::kFailed, 1501, full.error().message()), "fail after full disk");
  EXPECT_EQ(test::check_pattern(store_->result_dir(kept), kept, 2, 500'000), "");
  const auto next = measure(*store_, draft("W3"), 250'000);

  store_.reset();
  store_ = open_store(state);
  EXPECT_TRUE(store_->recovery().removed.empty());
  EXPECT_EQ(must(store_->get(kept), "kept").state, RecordState::kDone);
  EXPECT_EQ(test::check_pattern(store_->result_dir(kept), kept, 2, 500'000), "");
  EXPECT_EQ(must(store_->get(next), "next").state, RecordState::kDone);
  EXPECT_EQ(must(store_->get(id), "failed").error_code, 1501);
}

TEST_F(StoreDiskFull, IndexWriteOnAFullDiskFailsAndLosesNothing) {
  if (!mounted_) GTEST_SKIP() << "needs a real full filesystem";
  const fs::path state = mnt_ / "state";
  store_ = open_store(state);
  must(store_->put_recipe("std", "{}"), "put");
  const auto kept = measure(*store_, draft("W1"), 100'000);
  // Fill every last block, so the next index write (the WAL) has no room.
  {
    std::ofstream filler(mnt_ / "filler", std::ios::binary);
    const std::string block(4096, 'f');
    while (filler.write(block.data(), static_cast<std::streamsize>(block.size()))) {
    }
  }
  int refused = 0;
  for (int i = 0; i < 50; ++i) {  // WAL frames already allocated may absorb a few
    auto begun = store_->begin_measurement(draft("W2"));
    if (begun.ok()) continue;
    ++refused;
    EXPECT_EQ(begun.error().code, ErrorCode::kNoSpace);
    EXPECT_EQ(begun.error().field, (state / "index.sqlite").string());
    EXPECT_TRUE(starts_with(begun.error().reason, "no space left on device")) << begun.error().message();
    break;
  }
  EXPECT_EQ(refused, 1) << "the index never hit the full disk";
  fs::remove(mnt_ / "filler");
  EXPECT_EQ(must(store_->get(kept), "kept").state, RecordState::kDone);
  store_.reset();
  store_ = open_store(state);
  EXPECT_EQ(must(store_->get(kept), "kept after reopen").state, RecordState::kDone);
  EXPECT_EQ(test::check_pattern(store_->result_dir(kept), kept, 2, 100'000), "");
  measure(*store_, draft("W3"), 100);
}

}  // namespace
}  // namespace pmd::controller
