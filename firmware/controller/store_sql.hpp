// The store's internals shared by its three files (store.cpp: opening,
// recovery and the quota; store_recipes.cpp; store_measurements.cpp): the
// SQLite statement and transaction wrappers, the schema, the row reader
// and the small checks. Not a public header: only those files include it.
#pragma once

#include <sqlite3.h>
#include <sys/statvfs.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "controller/store.hpp"
#include "dataset/files.hpp"
#include "json/json_fields.hpp"

namespace pmd::controller::store_detail {

namespace fs = std::filesystem;


// 1: the first index; 2: measurements.reprocessed_from (added by ALTER TABLE
// when a version-1 index is opened).
constexpr int kSchemaVersion = 3;
constexpr std::size_t kMaxRecipeBytes = 1u << 20;
constexpr std::size_t kMaxErrorMessage = 1024;

inline std::int64_t now_unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

inline bool printable_ascii(const std::string& s) {
  return std::all_of(s.begin(), s.end(), [](char c) { return c >= 0x20 && c <= 0x7e; });
}

inline Status check_printable(const std::string& value, const std::string& field, std::size_t min_len,
                       std::size_t max_len) {
  if (value.size() < min_len || value.size() > max_len)
    return invalid(field, min_len > 0 && value.empty()
                              ? "must not be empty"
                              : "length " + std::to_string(value.size()) + " is outside " +
                                    std::to_string(min_len) + ".." + std::to_string(max_len));
  if (!printable_ascii(value)) return invalid(field, "must be printable ASCII (0x20..0x7e)");
  return Status::Ok();
}

inline bool is_decimal(const std::string& s) {
  return !s.empty() && s.size() <= 18 && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
}

inline Error io_error(const fs::path& path, const std::string& what, int err) {
  return Error{ErrorCode::kIo, path.string(), what + ": " + errno_text(err)};
}

// fill() may write with plain streams: every file and directory it made is
// fsynced here, so "done" always means durable whatever fill used. Also sums
// the bytes the quota counts.
inline Status sync_tree(const fs::path& root, std::uint64_t* bytes) {
  *bytes = 0;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    const fs::path& p = it->path();
    const auto st = it->symlink_status(ec);
    if (ec) break;
    if (fs::is_regular_file(st)) {
      PMD_TRY(fsync_file(p));
      *bytes += static_cast<std::uint64_t>(fs::file_size(p, ec));
      if (ec) break;
    } else if (fs::is_directory(st)) {
      PMD_TRY(fsync_dir(p));
    } else {
      return invalid(p.string(), "a result holds only regular files and directories");
    }
  }
  if (ec) return Error{ErrorCode::kIo, root.string(), "cannot walk the result directory: " + ec.message()};
  return Status::Ok();
}

// Whether a failed write failed for want of space: its code says so,
// or (a fill writing through iostreams loses errno) it is an I/O error on
// a filesystem with less than 64 KiB left when it failed.
inline bool out_of_space(const Error& e, const fs::path& on) {
  if (e.code == ErrorCode::kNoSpace) return true;
  struct statvfs v {};
  return e.code == ErrorCode::kIo && ::statvfs(on.c_str(), &v) == 0 &&
         static_cast<std::uint64_t>(v.f_bavail) * v.f_frsize < (64u << 10);
}

// A full disk says so in the words the operator searches for, naming the
// result, whichever write inside it hit the wall.
inline Error disk_full_or(Error e, const fs::path& on, const fs::path& where) {
  if (e.code == ErrorCode::kNoSpace && e.field == where.string()) return e;  // said so already, once is enough
  if (out_of_space(e, on))
    return Error{ErrorCode::kNoSpace, where.string(), "no space left on device (" + e.message() + ")"};
  return e;
}

// Moves a directory out of its visible name first, so that a removal cut
// short by a crash never leaves a partial result under results/<id>;
// recovery deletes whatever is left of the moved one.
inline void remove_dir_unseen(const fs::path& dir, const std::string& tag) {
  std::error_code ec;
  if (!fs::exists(dir, ec)) return;
  const fs::path gone = dir.parent_path() / ("." + dir.filename().string() + "." + tag + "-" +
                                             std::to_string(::getpid()));
  fs::rename(dir, gone, ec);
  fs::remove_all(ec ? dir : gone, ec);
}

// --- SQLite, always through prepared statements with bound parameters.

inline Error db_error(sqlite3* db, const fs::path& index, int rc, const std::string& what) {
  const int primary = rc & 0xff;
  const std::string msg = db ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
  if (primary == SQLITE_FULL) return Error{ErrorCode::kNoSpace, index.string(), "no space left on device (" + what + ")"};
  if (primary == SQLITE_NOTADB || primary == SQLITE_CORRUPT)
    return Error{ErrorCode::kFormat, index.string(),
                 "not a valid SQLite index (" + msg + "); restore it from a backup: pmdd starts no new index "
                 "over stored results"};
  if (primary == SQLITE_BUSY || primary == SQLITE_LOCKED)
    return Error{ErrorCode::kBusy, index.string(), "index is locked (" + what + ": " + msg + ")"};
  return Error{ErrorCode::kIo, index.string(), what + ": " + msg};
}

class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) { rc_ = sqlite3_prepare_v2(db, sql, -1, &s_, nullptr); }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  int prepare_rc() const { return rc_; }
  Stmt& bind(int i, std::int64_t v) { return note(sqlite3_bind_int64(s_, i, v)); }
  Stmt& bind(int i, const std::string& v) {
    return note(sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
  }
  Stmt& bind(int i, const std::optional<double>& v) {
    return note(v ? sqlite3_bind_double(s_, i, *v) : sqlite3_bind_null(s_, i));
  }
  Stmt& bind(int i, const std::optional<std::int64_t>& v) {
    return note(v ? sqlite3_bind_int64(s_, i, *v) : sqlite3_bind_null(s_, i));
  }
  // SQLITE_ROW, SQLITE_DONE, or an error (a failed prepare or bind included).
  int step() { return rc_ != SQLITE_OK ? rc_ : sqlite3_step(s_); }

  std::int64_t i64(int c) const { return sqlite3_column_int64(s_, c); }
  int i32(int c) const { return sqlite3_column_int(s_, c); }
  std::string text(int c) const {
    const auto* p = sqlite3_column_text(s_, c);
    return p ? std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(s_, c)))
             : std::string();
  }
  bool null(int c) const { return sqlite3_column_type(s_, c) == SQLITE_NULL; }
  std::optional<double> opt_double(int c) const {
    return null(c) ? std::nullopt : std::optional<double>(sqlite3_column_double(s_, c));
  }
  std::optional<std::int64_t> opt_i64(int c) const {
    return null(c) ? std::nullopt : std::optional<std::int64_t>(i64(c));
  }

 private:
  Stmt& note(int rc) {
    if (rc_ == SQLITE_OK && rc != SQLITE_OK) rc_ = rc;
    return *this;
  }
  sqlite3_stmt* s_ = nullptr;
  int rc_ = SQLITE_OK;
};

// BEGIN IMMEDIATE ... COMMIT; rolled back unless committed.
class Txn {
 public:
  Txn(sqlite3* db, const fs::path& index) : db_(db), index_(index) {}
  ~Txn() {
    if (open_ && !sqlite3_get_autocommit(db_)) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
  }
  Status begin() {
    const int rc = sqlite3_exec(db_, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(db_, index_, rc, "begin transaction");
    open_ = true;
    return Status::Ok();
  }
  Status commit() {
    const int rc = sqlite3_exec(db_, "COMMIT", nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(db_, index_, rc, "commit");
    open_ = false;
    return Status::Ok();
  }

 private:
  sqlite3* db_;
  const fs::path& index_;
  bool open_ = false;
};

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS recipes(
  name TEXT PRIMARY KEY NOT NULL,
  deleted_unix_ms INTEGER                -- NULL while the name may be used
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS recipe_versions(
  name TEXT NOT NULL REFERENCES recipes(name),
  version INTEGER NOT NULL CHECK(version >= 1),
  created_unix_ms INTEGER NOT NULL,
  bytes INTEGER NOT NULL,                -- size of recipes/<name>/<version>.json
  PRIMARY KEY(name, version)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS measurements(
  id INTEGER PRIMARY KEY AUTOINCREMENT,  -- AUTOINCREMENT: an id, and its results/<id>, is never reused
  wafer_id TEXT NOT NULL,
  lot TEXT NOT NULL,
  slot INTEGER NOT NULL,
  kind TEXT NOT NULL CHECK(kind IN ('single','pre','post')),
  recipe_name TEXT NOT NULL,
  recipe_version INTEGER NOT NULL,
  calibration_id TEXT NOT NULL,
  state TEXT NOT NULL CHECK(state IN ('running','done','failed','aborted','purged')),
  error_code INTEGER NOT NULL DEFAULT 0,
  error_message TEXT NOT NULL DEFAULT '',
  started_unix_ms INTEGER NOT NULL,
  finished_unix_ms INTEGER NOT NULL DEFAULT 0,
  stress_mean_mpa REAL, stress_x_center_mpa REAL, stress_y_center_mpa REAL,
  bow_um REAL, warp_um REAL, radius_m REAL,
  judgement TEXT NOT NULL DEFAULT 'none' CHECK(judgement IN ('none','pass','fail')),
  pre_id INTEGER REFERENCES measurements(id),
  bytes INTEGER NOT NULL DEFAULT 0,
  reprocessed_from INTEGER REFERENCES measurements(id),  -- schema 2: the measurement whose frames it used
  FOREIGN KEY(recipe_name, recipe_version) REFERENCES recipe_versions(name, version)
);
CREATE INDEX IF NOT EXISTS measurements_wafer ON measurements(wafer_id, kind, state);
CREATE INDEX IF NOT EXISTS measurements_state ON measurements(state);
CREATE INDEX IF NOT EXISTS measurements_started ON measurements(started_unix_ms);
CREATE INDEX IF NOT EXISTS measurements_pre ON measurements(pre_id);
CREATE TABLE IF NOT EXISTS request_ids(  -- schema 3: Start and Reprocess once per request id, across restarts
  key TEXT PRIMARY KEY NOT NULL,         -- "<method>\n<request id>"
  parameters TEXT NOT NULL,              -- the request's canonical text, to refuse a reuse for another
  measurement_id INTEGER NOT NULL,
  made_unix_ms INTEGER NOT NULL
);
)sql";

#define PMD_MEASUREMENT_COLUMNS                                                                                 \
  "id, wafer_id, lot, slot, kind, recipe_name, recipe_version, calibration_id, state, error_code, "            \
  "error_message, started_unix_ms, finished_unix_ms, stress_mean_mpa, stress_x_center_mpa, stress_y_center_mpa, " \
  "bow_um, warp_um, radius_m, judgement, pre_id, bytes, reprocessed_from"

// The schema's CHECK constraints hold every word to the enum's, so `fallback`
// is never taken on an index this code wrote.
template <class E>
E word_or(const Expected<E>& parsed, E fallback) {
  return parsed.ok() ? *parsed : fallback;
}

inline MeasurementRecord read_row(const Stmt& s) {
  MeasurementRecord r;
  r.id = s.i64(0);
  r.wafer_id = s.text(1);
  r.lot = s.text(2);
  r.slot = s.i32(3);
  r.kind = word_or(parse_kind(s.text(4), "kind"), MeasurementKind::kSingle);
  r.recipe_name = s.text(5);
  r.recipe_version = s.i32(6);
  r.calibration_id = s.text(7);
  r.state = word_or(parse_record_state(s.text(8), "state"), RecordState::kFailed);
  r.error_code = s.i32(9);
  r.error_message = s.text(10);
  r.started_unix_ms = s.i64(11);
  r.finished_unix_ms = s.i64(12);
  r.stress_mean_mpa = s.opt_double(13);
  r.stress_x_center_mpa = s.opt_double(14);
  r.stress_y_center_mpa = s.opt_double(15);
  r.bow_um = s.opt_double(16);
  r.warp_um = s.opt_double(17);
  r.radius_m = s.opt_double(18);
  r.judgement = word_or(parse_judgement(s.text(19), "judgement"), Judgement::kNone);
  r.pre_id = s.opt_i64(20);
  r.bytes = static_cast<std::uint64_t>(s.i64(21));
  r.reprocessed_from = s.opt_i64(22);
  return r;
}

inline fs::path recipe_file(const fs::path& state_dir, const std::string& name, int version) {
  return state_dir / "recipes" / name / (std::to_string(version) + ".json");
}

}  // namespace pmd::controller::store_detail

namespace pmd::controller {

// The one SQLite index and what guards it, shared by the recipe store and
// the measurement index (one file, one lock, one recovery).
struct StoreIndex {
  std::filesystem::path state_dir, index_path;
  StoreOptions options;
  std::mutex mu;  // guards db and MeasurementIndex's finishing set
  sqlite3* db = nullptr;
};

// Recipe versions: each immutable, files the truth, rows the index
// (Store's recipe calls, documented there).
class RecipeStore {
 public:
  explicit RecipeStore(StoreIndex& ix) : ix_(ix) {}
  Expected<int> put_recipe(const std::string& name, const std::string& json_text);
  Expected<RecipeVersion> get_recipe(const std::string& name, std::optional<int> version = std::nullopt);
  Expected<std::vector<RecipeVersion>> list_recipes();
  Status delete_recipe(const std::string& name);

 private:
  Expected<std::optional<RecipeVersion>> latest_locked(const std::string& name, bool* deleted);
  StoreIndex& ix_;
};

// The measurements: their rows, their result directories and the quota
// (Store's measurement calls, documented there).
class MeasurementIndex {
 public:
  explicit MeasurementIndex(StoreIndex& ix) : ix_(ix) {}
  Expected<std::int64_t> begin_measurement(MeasurementRecord draft);
  Expected<FinishOutcome> finish_measurement(std::int64_t id, const std::function<Status(const std::filesystem::path& dir)>& fill,
                                             const MeasurementRecord& final_fields);
  Status fail_measurement(std::int64_t id, RecordState state, int error_code, const std::string& message);
  Expected<MeasurementRecord> get(std::int64_t id);
  Expected<std::vector<MeasurementRecord>> query(const MeasurementQuery& q);
  Expected<std::optional<MeasurementRecord>> latest_pre(const std::string& wafer_id);
  std::filesystem::path result_dir(std::int64_t id) const;
  std::filesystem::path spool_dir(std::int64_t id) const;
  Expected<std::uint64_t> used_bytes();
  Status enforce_quota(std::int64_t keep_id, FinishOutcome* out);  // lock held

 private:
  Expected<MeasurementRecord> get_locked(std::int64_t id);
  StoreIndex& ix_;
  std::set<std::int64_t> finishing_;  // ids inside finish_measurement(), under ix_.mu
};

}  // namespace pmd::controller
