// The durable result store of pmdd (docs/store.md): recipe versions and
// measurement results on disk, indexed by one SQLite file. Store owns the
// state directory's lock, the index and the crash recovery (store.cpp), and
// serves two parts over that one index: the recipe store (RecipeStore,
// store_recipes.cpp) and the measurement index (MeasurementIndex,
// store_measurements.cpp, with the result directories and the quota). Both
// are declared in store_sql.hpp with what they share; callers use Store.
//
// Layout under the state directory (docs/store.md):
//   <state>/index.sqlite            the index (WAL mode, synchronous=FULL)
//   <state>/lock                    flock()ed while a Store is open
//   <state>/results/<id>/           one directory per finished measurement
//   <state>/results/.frames-<id>/   a running measurement's kept raw frames
//   <state>/recipes/<name>/<v>.json each recipe version, immutable
//
// The guarantees, in one place:
//  - A measurement is visible as "done" only after its files are durable:
//    the result directory is filled under a temporary name, every file and
//    the directory are fsynced, it is renamed to results/<id>, and only then
//    is the row updated, in one transaction (DESIGN.md "Persistence").
//  - After a crash (kill -9, power loss) the next open() repairs: rows left
//    "running" become "aborted", and anything under results/ that is not
//    the directory of a "done" row (temporaries, a renamed directory whose
//    row never committed, a purge cut short) is removed.
//  - A failure (full disk, a fill that fails, an abort while writing)
//    changes no stored result and marks nothing done.
//
// Threads: every public member may be called from any thread; one mutex
// guards the SQLite connection. finish_measurement() runs `fill` without
// holding it, so a long write never blocks queries.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "controller/record_enums.hpp"
#include "base/status.hpp"

struct sqlite3;  // the connection is private: callers never see SQLite

namespace pmd::controller {

struct StoreOptions {
  // Upper bound on the bytes of all "done" result directories; 0 = none.
  // Enforced after each finish_measurement() and at open() (see purge rules
  // on finish_measurement).
  std::uint64_t quota_bytes = 0;
  // error_code given to rows found "running" at open (the process died):
  // the controller's numbered code for "interrupted", from its table.
  int interrupted_error_code = 0;
};

struct RecipeVersion {
  std::string name;
  int version = 0;
  std::string json_text;
  std::int64_t created_unix_ms = 0;
};

struct MeasurementRecord {
  std::int64_t id = 0;
  std::string wafer_id;  // 1..32 printable ASCII
  std::string lot;       // 0..16 printable ASCII
  int slot = 0;          // 0..255
  MeasurementKind kind = MeasurementKind::kSingle;
  std::string recipe_name;
  int recipe_version = 0;
  std::string calibration_id;  // 0..128 printable ASCII
  RecordState state = RecordState::kRunning;
  int error_code = 0;          // the controller's numbered code (failed/aborted)
  std::string error_message;
  std::int64_t started_unix_ms = 0, finished_unix_ms = 0;
  std::optional<double> stress_mean_mpa, stress_x_center_mpa, stress_y_center_mpa, bow_um, warp_um, radius_m;
  Judgement judgement = Judgement::kNone;
  std::optional<std::int64_t> pre_id;  // a post measurement: the pre it was paired with
  std::uint64_t bytes = 0;             // size of its result directory (sum of file sizes)
  // A reprocessing: the done measurement of the same wafer and kind whose
  // raw frames it processed again.
  std::optional<std::int64_t> reprocessed_from;
};

struct MeasurementQuery {
  std::optional<std::string> wafer_id, lot;
  std::optional<RecordState> state;
  std::optional<MeasurementKind> kind;
  std::optional<std::string> recipe_name;
  std::optional<std::int64_t> from_unix_ms, to_unix_ms;  // started_unix_ms in [from, to)
  std::optional<std::int64_t> before_id;                 // paging: only ids below this one
  int limit = 100;                                       // 1..10000
};

// What open() repaired, for the daemon's log.
struct RecoveryReport {
  std::vector<std::int64_t> aborted;       // rows that were "running"
  std::vector<std::string> removed;        // entries removed under results/ and recipes/
  std::vector<std::int64_t> missing;       // "done" rows whose directory had gone: now "purged"
  std::vector<std::int64_t> purged;        // purged to meet the quota at open
};

// What finish_measurement() did beyond marking the measurement done.
struct FinishOutcome {
  std::vector<std::int64_t> purged;  // measurements whose files were deleted for the quota
  bool over_quota = false;           // still over the quota: nothing more could be purged
};

struct StoreIndex;
class RecipeStore;
class MeasurementIndex;

class Store {
 public:
  // Opens (creating if needed) the store in state_dir and recovers from a
  // crash. Errors: kBusy if another Store holds the directory (any process);
  // kFormat naming index.sqlite if it is not an SQLite database or has a
  // newer schema; kNotFound if index.sqlite is missing or empty while
  // results/ or recipes/ hold files (a new empty index would let recovery
  // delete them); kIo otherwise.
  static Expected<std::unique_ptr<Store>> open(const std::filesystem::path& state_dir, StoreOptions options = {});
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  // --- Recipes: each version immutable, files the truth, rows the index.
  // Returns the new version number (1, 2, ...); text identical to the latest
  // version returns that version and stores nothing. Putting a deleted name
  // again revives it with the next version number. json_text must be JSON
  // (1 byte .. 1 MiB); its schema is the recipe module's business.
  Expected<int> put_recipe(const std::string& name, const std::string& json_text);
  // The latest version when `version` is unset (kNotFound if the name was
  // deleted); any stored version, deleted name or not, when it is set.
  Expected<RecipeVersion> get_recipe(const std::string& name, std::optional<int> version = std::nullopt);
  // The latest version of each name not deleted, by name.
  Expected<std::vector<RecipeVersion>> list_recipes();
  // No new measurement may use the name; every version stays readable by
  // number, so measurements that used one can always be reprocessed.
  Status delete_recipe(const std::string& name);

  // --- Measurements.
  // Validates the draft (every error names its field), checks that its
  // recipe version exists and is not deleted, and, for a post with pre_id,
  // that pre_id is a "done" pre of the same wafer; commits a "running" row
  // and returns its id. started_unix_ms = 0 means now. id, state, metrics,
  // judgement, bytes, errors and finished time of the draft are ignored.
  // reprocessed_from, if set, must be a done measurement of the same wafer
  // id and kind; the quota keeps it while this one runs.
  Expected<std::int64_t> begin_measurement(MeasurementRecord draft);

  // Writes results/<id> through `fill` (given a temporary directory to fill;
  // the store fsyncs every file in it, so `fill` may use plain writes), then
  // sets the row "done" with final_fields' metrics, judgement and
  // finished_unix_ms (0 = now) and the directory's bytes, in one
  // transaction. Then, if the done results exceed the quota, deletes the
  // files of the oldest done measurements (their rows stay, state "purged")
  // until under it: never the one just written, never a pre referenced by a
  // running or done post.
  // On failure nothing is done and the row stays "running" for the caller to
  // fail_measurement() with its code: kIo naming the path with "no space
  // left on device" on a full disk, fill's own error, kInvalidArgument if the
  // row is not running (or was failed/aborted while fill ran: its files are
  // then discarded), kBusy if another finish of the same id is under way.
  // fill may be called from any thread; it runs without the store's lock.
  Expected<FinishOutcome> finish_measurement(std::int64_t id,
                                             const std::function<Status(const std::filesystem::path& dir)>& fill,
                                             const MeasurementRecord& final_fields);
  // A running measurement ends "failed" or "aborted" with the controller's
  // code and message (truncated to 1024 bytes).
  Status fail_measurement(std::int64_t id, RecordState state, int error_code, const std::string& message);

  Expected<MeasurementRecord> get(std::int64_t id);
  // Newest first (by id, which grows in begin order).
  Expected<std::vector<MeasurementRecord>> query(const MeasurementQuery& q);
  // The latest "done" pre of that wafer, or nullopt: what a post pairs with.
  Expected<std::optional<MeasurementRecord>> latest_pre(const std::string& wafer_id);

  // Where a measurement's files are; meaningful only while its row is "done".
  std::filesystem::path result_dir(std::int64_t id) const;
  // Where a running measurement may put files before its result directory
  // is filled (pmdd writes kept raw frames there as they are captured, and
  // links them into the result): results/.frames-<id>, on the results' file
  // system. Its owner removes it; open() removes any that a crash left.
  std::filesystem::path spool_dir(std::int64_t id) const;
  const std::filesystem::path& state_dir() const;
  const RecoveryReport& recovery() const { return recovery_; }
  // Bytes of all done results, as the quota counts them.
  Expected<std::uint64_t> used_bytes();
  // A new quota (0: none), enforced from the next finished measurement on
  // (Config.Set applies store.quota_mb so, without a restart).
  void set_quota(std::uint64_t bytes);

  // --- Request ids (api/request_ids.hpp): which measurement a client's
  // request id started, kept in the index so that a retry after a restart
  // of pmdd finds it. `key` is "<method>\n<request id>".
  struct RequestIdRow {
    std::string parameters;  // the request's canonical text
    std::int64_t measurement_id = 0;
  };
  Expected<std::optional<RequestIdRow>> find_request_id(const std::string& key);
  // Remembered (a key seen again keeps its first row); then only the
  // newest `keep` are kept.
  Status remember_request_id(const std::string& key, const RequestIdRow& row, std::size_t keep);

 private:
  Store(std::filesystem::path state_dir, StoreOptions options);
  Status init();                                  // schema, then recover()
  Status lock_state_dir();                        // flock on <state>/lock: one store per directory
  Status open_index();
  Status migrate_schema();
  Status recover();                               // the crash repair described above
  Status recover_rows(std::set<std::int64_t>& done);
  Status recover_results(const std::set<std::int64_t>& done);
  Status recover_recipes();
  Status refuse_new_index_over_stored_files(const std::string& how) const;
  std::unique_ptr<StoreIndex> ix_;                 // the index, its lock and paths, shared by:
  std::unique_ptr<RecipeStore> recipes_;           // store_recipes.cpp
  std::unique_ptr<MeasurementIndex> measurements_;  // store_measurements.cpp
  int lock_fd_ = -1;                               // flock on <state>/lock, held for the Store's life
  RecoveryReport recovery_;
};

// Input checks, exposed for the controller's own early validation (recipes,
// the gRPC service): each returns an error naming `field`. The one rule
// for each identifier a measurement carries (docs/api.md): a wafer id is
// 1 .. 32 printable ASCII characters, a lot 0 .. 16, a slot 0 .. 255.
Status validate_wafer_id(const std::string& wafer_id, const std::string& field = "wafer_id");
Status validate_lot(const std::string& lot, const std::string& field = "lot");
Status validate_slot(long long slot, const std::string& field = "slot");
Status validate_recipe_name(const std::string& name, const std::string& field = "recipe_name");

}  // namespace pmd::controller
