#include "controller/store.hpp"

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/file.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <exception>
#include <new>
#include <utility>

#include "dataset/files.hpp"
#include "json/json_fields.hpp"

namespace pmd::controller {

namespace fs = std::filesystem;

namespace {

// 1: the first index; 2: measurements.reprocessed_from (added by ALTER TABLE
// when a version-1 index is opened).
constexpr int kSchemaVersion = 2;
constexpr std::size_t kMaxRecipeBytes = 1u << 20;
constexpr std::size_t kMaxErrorMessage = 1024;

std::int64_t now_unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

bool printable_ascii(const std::string& s) {
  return std::all_of(s.begin(), s.end(), [](char c) { return c >= 0x20 && c <= 0x7e; });
}

Status check_printable(const std::string& value, const std::string& field, std::size_t min_len,
                       std::size_t max_len) {
  if (value.size() < min_len || value.size() > max_len)
    return invalid(field, min_len > 0 && value.empty()
                              ? "must not be empty"
                              : "length " + std::to_string(value.size()) + " is outside " +
                                    std::to_string(min_len) + ".." + std::to_string(max_len));
  if (!printable_ascii(value)) return invalid(field, "must be printable ASCII (0x20..0x7e)");
  return Status::Ok();
}

bool is_decimal(const std::string& s) {
  return !s.empty() && s.size() <= 18 && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
}

Error io_error(const fs::path& path, const std::string& what, int err) {
  return Error{ErrorCode::kIo, path.string(), what + ": " + errno_text(err)};
}

// fill() may write with plain streams: every file and directory it made is
// fsynced here, so "done" always means durable whatever fill used. Also sums
// the bytes the quota counts.
Status sync_tree(const fs::path& root, std::uint64_t* bytes) {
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
bool out_of_space(const Error& e, const fs::path& on) {
  if (e.code == ErrorCode::kNoSpace) return true;
  struct statvfs v {};
  return e.code == ErrorCode::kIo && ::statvfs(on.c_str(), &v) == 0 &&
         static_cast<std::uint64_t>(v.f_bavail) * v.f_frsize < (64u << 10);
}

// A full disk says so in the words the operator searches for, naming the
// result, whichever write inside it hit the wall.
Error disk_full_or(Error e, const fs::path& on, const fs::path& where) {
  if (out_of_space(e, on))
    return Error{ErrorCode::kNoSpace, where.string(), "no space left on device (" + e.message() + ")"};
  return e;
}

// Moves a directory out of its visible name first, so that a removal cut
// short by a crash never leaves a partial result under results/<id>;
// recovery deletes whatever is left of the moved one.
void remove_dir_unseen(const fs::path& dir, const std::string& tag) {
  std::error_code ec;
  if (!fs::exists(dir, ec)) return;
  const fs::path gone = dir.parent_path() / ("." + dir.filename().string() + "." + tag + "-" +
                                             std::to_string(::getpid()));
  fs::rename(dir, gone, ec);
  fs::remove_all(ec ? dir : gone, ec);
}

// --- SQLite, always through prepared statements with bound parameters.

Error db_error(sqlite3* db, const fs::path& index, int rc, const std::string& what) {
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

MeasurementRecord read_row(const Stmt& s) {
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

fs::path recipe_file(const fs::path& state_dir, const std::string& name, int version) {
  return state_dir / "recipes" / name / (std::to_string(version) + ".json");
}

}  // namespace

// --- validation

Status validate_wafer_id(const std::string& wafer_id, const std::string& field) {
  return check_printable(wafer_id, field, 1, 32);
}

Status validate_lot(const std::string& lot, const std::string& field) { return check_printable(lot, field, 0, 16); }

Status validate_slot(long long slot, const std::string& field) {
  if (slot < 0 || slot > 255) return invalid(field, std::to_string(slot) + " is outside 0..255");
  return Status::Ok();
}

Status validate_recipe_name(const std::string& name, const std::string& field) {
  if (name.empty() || name.size() > 64)
    return invalid(field, name.empty() ? "must not be empty" : "longer than 64 characters");
  const bool ok = std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' || c == '_' ||
           c == '-';
  });
  if (!ok) return invalid(field, "'" + (printable_ascii(name) ? name : std::string("?")) + "' may hold only A-Z a-z 0-9 . _ -");
  // It names a directory: "." and ".." would be another one.
  if (name == "." || name == "..") return invalid(field, "'" + name + "' is not a usable name");
  return Status::Ok();
}

// --- open and recovery

Store::Store(fs::path state_dir, StoreOptions options)
    : state_dir_(std::move(state_dir)), index_path_(state_dir_ / "index.sqlite"), options_(options) {}

Store::~Store() {
  if (db_) sqlite3_close_v2(db_);
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

Expected<std::unique_ptr<Store>> Store::open(const fs::path& state_dir, StoreOptions options) {
  if (state_dir.empty()) return invalid("state_dir", "must not be empty");
  std::unique_ptr<Store> store(new Store(state_dir, options));
  PMD_TRY(store->init());
  return store;
}

// A new empty index over stored files would make recovery delete every one
// of them (no row, so not a result): refused, whatever emptied the index.
Status Store::refuse_new_index_over_stored_files(const std::string& how) const {
  std::error_code ec;
  std::size_t results = 0, recipes = 0;
  for (const auto& e : fs::directory_iterator(state_dir_ / "results", ec))
    if (is_decimal(e.path().filename().string())) ++results;
  for (const auto& dir : fs::directory_iterator(state_dir_ / "recipes", ec))
    for (const auto& f : fs::directory_iterator(dir.path(), ec))
      if (f.path().extension() == ".json") ++recipes;
  if (results + recipes == 0) return Status::Ok();
  return Error{ErrorCode::kNotFound, index_path_.string(),
               how + ", but the state directory holds " + std::to_string(results) + " results and " +
                   std::to_string(recipes) + " recipe versions; restore the index from a backup"};
}

Status Store::init() {
  std::error_code ec;
  PMD_TRY(make_dir_durable(state_dir_));
  PMD_TRY(lock_state_dir());
  const fs::path results = state_dir_ / "results";
  if (!fs::exists(index_path_, ec)) PMD_TRY(refuse_new_index_over_stored_files("missing"));
  PMD_TRY(make_dir_durable(results));
  PMD_TRY(make_dir_durable(state_dir_ / "recipes"));
  PMD_TRY(open_index());
  PMD_TRY(migrate_schema());
  PMD_TRY(recover());
  FinishOutcome quota;
  PMD_TRY(enforce_quota(-1, &quota));
  recovery_.purged = std::move(quota.purged);
  return Status::Ok();
}

Status Store::lock_state_dir() {
  // Two daemons on one state directory would each "recover" the other's
  // running measurement; the kernel drops the lock when a process dies.
  const fs::path lock_path = state_dir_ / "lock";
  lock_fd_ = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd_ < 0) return io_error(lock_path, "cannot open", errno);
  if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    if (err == EWOULDBLOCK)
      return Error{ErrorCode::kBusy, state_dir_.string(), "state directory is in use by another store (pmdd running?)"};
    return io_error(lock_path, "cannot lock", err);
  }
  return Status::Ok();
}

// The index opened in WAL mode with full sync, and checked: a file that is
// not a database, or whose pages are damaged, is refused here.
Status Store::open_index() {
  int rc = sqlite3_open_v2(index_path_.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX,
                           nullptr);
  if (rc != SQLITE_OK) return db_error(db_, index_path_, rc, "cannot open");
  sqlite3_extended_result_codes(db_, 1);
  sqlite3_busy_timeout(db_, 5000);

  // The first statement reads the header: a file that is not a database
  // fails here (SQLITE_NOTADB), before anything could write to it.
  {
    Stmt s(db_, "PRAGMA journal_mode=WAL");
    rc = s.step();
    if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "set WAL mode");
    if (s.text(0) != "wal")
      return Error{ErrorCode::kIo, index_path_.string(), "cannot use WAL mode (journal_mode is " + s.text(0) + ")"};
  }
  for (const char* pragma : {"PRAGMA synchronous=FULL", "PRAGMA foreign_keys=ON"}) {
    rc = sqlite3_exec(db_, pragma, nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(db_, index_path_, rc, pragma);
  }
  {
    // A header that parses does not mean the pages do.
    Stmt s(db_, "PRAGMA quick_check");
    rc = s.step();
    if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "quick_check");
    if (std::string first = s.text(0); first != "ok") {
      std::replace(first.begin(), first.end(), '\n', ' ');  // the one line a tool prints
      return Error{ErrorCode::kFormat, index_path_.string(),
                   "not a valid SQLite index (quick_check: " + first + "); restore it from a backup: pmdd "
                   "starts no new index over stored results"};
    }
  }
  return Status::Ok();
}

// The schema created, or upgraded in place from an older version; a newer
// one is refused.
Status Store::migrate_schema() {
  int rc = SQLITE_OK;
  int version = 0;
  {
    Stmt s(db_, "PRAGMA user_version");
    rc = s.step();
    if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "read schema version");
    version = s.i32(0);
  }
  if (version > kSchemaVersion)
    return Error{ErrorCode::kFormat, index_path_.string(),
                 "schema version " + std::to_string(version) + " is newer than this pmdd's (" +
                     std::to_string(kSchemaVersion) + ")"};
  if (version == 0) PMD_TRY(refuse_new_index_over_stored_files("empty (no schema)"));
  if (version < kSchemaVersion) {
    Txn t(db_, index_path_);
    PMD_TRY(t.begin());
    // A version-1 index gains the column in place; CREATE ... IF NOT EXISTS
    // then leaves its tables as they are.
    if (version == 1) {
      rc = sqlite3_exec(db_, "ALTER TABLE measurements ADD COLUMN reprocessed_from INTEGER REFERENCES measurements(id)", nullptr,
                        nullptr, nullptr);
      if (rc != SQLITE_OK) return db_error(db_, index_path_, rc, "upgrade schema 1 to 2");
    }
    rc = sqlite3_exec(db_, kSchema, nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(db_, index_path_, rc, "create schema");
    rc = sqlite3_exec(db_, ("PRAGMA user_version=" + std::to_string(kSchemaVersion)).c_str(), nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(db_, index_path_, rc, "set schema version");
    PMD_TRY(t.commit());
  }
  return Status::Ok();
}

Status Store::recover() {
  std::set<std::int64_t> done;
  PMD_TRY(recover_rows(done));
  PMD_TRY(recover_results(done));
  return recover_recipes();
}

// Rows left running are aborted (interrupted); the done ones are listed.
Status Store::recover_rows(std::set<std::int64_t>& done) {
  const std::int64_t now = now_unix_ms();
  {
    Txn t(db_, index_path_);
    PMD_TRY(t.begin());
    {
      Stmt s(db_, "SELECT id FROM measurements WHERE state = 'running' ORDER BY id");
      int rc;
      while ((rc = s.step()) == SQLITE_ROW) recovery_.aborted.push_back(s.i64(0));
      if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "find running measurements");
    }
    {
      Stmt s(db_,
             "UPDATE measurements SET state = 'aborted', error_code = ?1, finished_unix_ms = ?2, "
             "error_message = 'interrupted: pmdd stopped while this measurement was running' "
             "WHERE state = 'running'");
      s.bind(1, static_cast<std::int64_t>(options_.interrupted_error_code)).bind(2, now);
      const int rc = s.step();
      if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "abort interrupted measurements");
    }
    {
      Stmt s(db_, "SELECT id FROM measurements WHERE state = 'done'");
      int rc;
      while ((rc = s.step()) == SQLITE_ROW) done.insert(s.i64(0));
      if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "list done measurements");
    }
    PMD_TRY(t.commit());
  }
  return Status::Ok();
}

Status Store::recover_results(const std::set<std::int64_t>& done) {
  // results/ is the store's alone: anything but a done row's directory is a
  // temporary, a rename whose row never committed, or a cut-short removal.
  const fs::path results = state_dir_ / "results";
  std::error_code ec;
  std::set<std::int64_t> present;
  std::vector<fs::path> doomed;
  for (const auto& e : fs::directory_iterator(results, ec)) {
    const std::string name = e.path().filename().string();
    if (is_decimal(name) && done.count(std::stoll(name)) && e.is_directory(ec))
      present.insert(std::stoll(name));
    else
      doomed.push_back(e.path());
  }
  if (ec) return Error{ErrorCode::kIo, results.string(), "cannot list: " + ec.message()};
  for (const auto& p : doomed) {
    fs::remove_all(p, ec);
    if (ec) return Error{ErrorCode::kIo, p.string(), "cannot remove leftover: " + ec.message()};
    recovery_.removed.push_back(p.string());
  }
  if (!doomed.empty()) PMD_TRY(fsync_dir(results));

  for (std::int64_t id : done)
    if (!present.count(id)) recovery_.missing.push_back(id);
  if (!recovery_.missing.empty()) {
    // Someone removed files by hand: the row says so instead of lying "done".
    Txn t(db_, index_path_);
    PMD_TRY(t.begin());
    for (std::int64_t id : recovery_.missing) {
      Stmt s(db_,
             "UPDATE measurements SET state = 'purged', error_message = 'result directory missing at open' "
             "WHERE id = ?1");
      s.bind(1, id);
      const int rc = s.step();
      if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "mark missing results");
    }
    PMD_TRY(t.commit());
  }
  return Status::Ok();
}

Status Store::recover_recipes() {
  std::error_code ec;
  // recipes/: a version file whose row never committed, and temporaries.
  // Other files are left alone.
  std::set<std::pair<std::string, int>> versions;
  {
    Stmt s(db_, "SELECT name, version FROM recipe_versions");
    int rc;
    while ((rc = s.step()) == SQLITE_ROW) versions.insert({s.text(0), s.i32(1)});
    if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "list recipe versions");
  }
  for (const auto& dir : fs::directory_iterator(state_dir_ / "recipes", ec)) {
    if (!dir.is_directory(ec)) continue;
    std::vector<fs::path> stale;
    for (const auto& f : fs::directory_iterator(dir.path(), ec)) {
      const std::string fname = f.path().filename().string();
      const std::string stem = f.path().stem().string();
      const bool temp = fname.find(".tmp-") != std::string::npos;
      const bool orphan = f.path().extension() == ".json" && is_decimal(stem) && stem.size() <= 9 &&
                          !versions.count({dir.path().filename().string(), std::stoi(stem)});
      if (temp || orphan) stale.push_back(f.path());
    }
    for (const auto& p : stale) {
      fs::remove(p, ec);
      recovery_.removed.push_back(p.string());
    }
    if (!stale.empty()) PMD_TRY(fsync_dir(dir.path()));
  }
  return Status::Ok();
}

// --- recipes

Expected<std::optional<RecipeVersion>> Store::latest_recipe_locked(const std::string& name, bool* deleted) {
  *deleted = false;
  Stmt s(db_,
         "SELECT r.deleted_unix_ms, v.version, v.created_unix_ms, v.bytes FROM recipes r "
         "JOIN recipe_versions v ON v.name = r.name WHERE r.name = ?1 ORDER BY v.version DESC LIMIT 1");
  s.bind(1, name);
  const int rc = s.step();
  if (rc == SQLITE_DONE) return std::optional<RecipeVersion>();
  if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "read recipe");
  *deleted = !s.null(0);
  RecipeVersion v{name, s.i32(1), {}, s.i64(2)};
  const auto bytes = static_cast<std::uint64_t>(s.i64(3));
  const fs::path file = recipe_file(state_dir_, name, v.version);
  PMD_TRY_ASSIGN(v.json_text, read_text(file));
  if (v.json_text.size() != bytes)
    return Error{ErrorCode::kFormat, file.string(),
                 "holds " + std::to_string(v.json_text.size()) + " bytes, the index says " + std::to_string(bytes)};
  return std::optional<RecipeVersion>(std::move(v));
}

Expected<int> Store::put_recipe(const std::string& name, const std::string& json_text) {
  PMD_TRY(validate_recipe_name(name, "name"));
  if (json_text.empty() || json_text.size() > kMaxRecipeBytes)
    return invalid("json_text", "size " + std::to_string(json_text.size()) + " bytes is outside 1.." +
                                    std::to_string(kMaxRecipeBytes));
  PMD_TRY(jf::parse_json_text(json_text, "json_text"));

  std::lock_guard lock(mu_);
  bool deleted = false;
  PMD_TRY_ASSIGN(const auto latest, latest_recipe_locked(name, &deleted));
  if (latest && !deleted && latest->json_text == json_text) return latest->version;
  const int version = latest ? latest->version + 1 : 1;

  // The file first, durable; then the row. A crash between leaves a file
  // without a row, which recovery removes and the next put would replace.
  const fs::path file = recipe_file(state_dir_, name, version);
  PMD_TRY(make_dir_durable(file.parent_path()));
  PMD_TRY(write_text_atomic(file, json_text));
  auto undo = [&](Error e) -> Error {
    std::error_code ec;
    fs::remove(file, ec);
    return e;
  };
  Txn t(db_, index_path_);
  if (Status st = t.begin(); !st.ok()) return undo(st.error());
  {
    Stmt s(db_,
           "INSERT INTO recipes(name, deleted_unix_ms) VALUES(?1, NULL) "
           "ON CONFLICT(name) DO UPDATE SET deleted_unix_ms = NULL");
    s.bind(1, name);
    const int rc = s.step();
    if (rc != SQLITE_DONE) return undo(db_error(db_, index_path_, rc, "store recipe"));
  }
  {
    Stmt s(db_, "INSERT INTO recipe_versions(name, version, created_unix_ms, bytes) VALUES(?1, ?2, ?3, ?4)");
    s.bind(1, name).bind(2, std::int64_t{version}).bind(3, now_unix_ms()).bind(4, static_cast<std::int64_t>(json_text.size()));
    const int rc = s.step();
    if (rc != SQLITE_DONE) return undo(db_error(db_, index_path_, rc, "store recipe version"));
  }
  if (Status st = t.commit(); !st.ok()) return undo(st.error());
  return version;
}

Expected<RecipeVersion> Store::get_recipe(const std::string& name, std::optional<int> version) {
  PMD_TRY(validate_recipe_name(name, "name"));
  std::lock_guard lock(mu_);
  if (!version) {
    bool deleted = false;
    PMD_TRY_ASSIGN(auto latest, latest_recipe_locked(name, &deleted));
    if (!latest) return Error{ErrorCode::kNotFound, "name", "no recipe '" + name + "'"};
    if (deleted)
      return Error{ErrorCode::kNotFound, "name",
                   "recipe '" + name + "' was deleted (its versions stay readable by number)"};
    return std::move(*latest);
  }
  Stmt s(db_, "SELECT created_unix_ms, bytes FROM recipe_versions WHERE name = ?1 AND version = ?2");
  s.bind(1, name).bind(2, std::int64_t{*version});
  const int rc = s.step();
  if (rc == SQLITE_DONE)
    return Error{ErrorCode::kNotFound, "version", "recipe '" + name + "' has no version " + std::to_string(*version)};
  if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "read recipe version");
  RecipeVersion v{name, *version, {}, s.i64(0)};
  const auto bytes = static_cast<std::uint64_t>(s.i64(1));
  const fs::path file = recipe_file(state_dir_, name, *version);
  PMD_TRY_ASSIGN(v.json_text, read_text(file));
  if (v.json_text.size() != bytes)
    return Error{ErrorCode::kFormat, file.string(),
                 "holds " + std::to_string(v.json_text.size()) + " bytes, the index says " + std::to_string(bytes)};
  return v;
}

Expected<std::vector<RecipeVersion>> Store::list_recipes() {
  std::vector<std::string> names;
  {
    std::lock_guard lock(mu_);
    Stmt s(db_, "SELECT name FROM recipes WHERE deleted_unix_ms IS NULL ORDER BY name");
    int rc;
    while ((rc = s.step()) == SQLITE_ROW) names.push_back(s.text(0));
    if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "list recipes");
  }
  std::vector<RecipeVersion> out;
  for (const auto& name : names) {
    auto v = get_recipe(name);
    if (!v.ok() && v.error().code == ErrorCode::kNotFound) continue;  // deleted since the list was read
    if (!v.ok()) return v.error();
    out.push_back(std::move(*v));
  }
  return out;
}

Status Store::delete_recipe(const std::string& name) {
  PMD_TRY(validate_recipe_name(name, "name"));
  std::lock_guard lock(mu_);
  Stmt s(db_, "UPDATE recipes SET deleted_unix_ms = ?2 WHERE name = ?1 AND deleted_unix_ms IS NULL");
  s.bind(1, name).bind(2, now_unix_ms());
  const int rc = s.step();
  if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "delete recipe");
  if (sqlite3_changes(db_) == 0) return Error{ErrorCode::kNotFound, "name", "no recipe '" + name + "' to delete"};
  return Status::Ok();
}

// --- measurements

Expected<std::int64_t> Store::begin_measurement(MeasurementRecord d) {
  PMD_TRY(validate_wafer_id(d.wafer_id));
  PMD_TRY(validate_lot(d.lot));
  PMD_TRY(validate_slot(d.slot));
  PMD_TRY(validate_recipe_name(d.recipe_name));
  if (d.recipe_version < 1) return invalid("recipe_version", std::to_string(d.recipe_version) + " is below 1");
  PMD_TRY(check_printable(d.calibration_id, "calibration_id", 0, 128));
  if (d.started_unix_ms < 0) return invalid("started_unix_ms", "must not be negative");
  if (d.pre_id && d.kind != MeasurementKind::kPost) return invalid("pre_id", "only a post measurement pairs with a pre");
  if (d.reprocessed_from && *d.reprocessed_from < 1) return invalid("reprocessed_from", "must be a measurement id");
  if (d.started_unix_ms == 0) d.started_unix_ms = now_unix_ms();

  std::lock_guard lock(mu_);
  {
    Stmt s(db_,
           "SELECT r.deleted_unix_ms FROM recipe_versions v JOIN recipes r ON r.name = v.name "
           "WHERE v.name = ?1 AND v.version = ?2");
    s.bind(1, d.recipe_name).bind(2, std::int64_t{d.recipe_version});
    const int rc = s.step();
    if (rc == SQLITE_DONE)
      return invalid("recipe_version", "recipe '" + d.recipe_name + "' has no version " +
                                           std::to_string(d.recipe_version));
    if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "check recipe");
    if (!s.null(0)) return invalid("recipe_name", "recipe '" + d.recipe_name + "' was deleted");
  }
  if (d.pre_id) {
    auto pre = get_locked(*d.pre_id);
    if (!pre.ok()) return invalid("pre_id", "no measurement " + std::to_string(*d.pre_id));
    if (pre->kind != MeasurementKind::kPre)
      return invalid("pre_id", "measurement " + std::to_string(*d.pre_id) + " is a " + to_string(pre->kind) + ", not a pre");
    if (pre->wafer_id != d.wafer_id)
      return invalid("pre_id", "measurement " + std::to_string(*d.pre_id) + " is of wafer '" + pre->wafer_id + "'");
    if (pre->state != RecordState::kDone)
      return invalid("pre_id", "measurement " + std::to_string(*d.pre_id) + " is " + to_string(pre->state) + ", not done");
  }
  if (d.reprocessed_from) {
    // Its frames are read while this one runs: it must be done (and the
    // quota keeps it until this one ends, see enforce_quota).
    auto src = get_locked(*d.reprocessed_from);
    if (!src.ok()) return invalid("reprocessed_from", "no measurement " + std::to_string(*d.reprocessed_from));
    if (src->state != RecordState::kDone)
      return invalid("reprocessed_from", "measurement " + std::to_string(*d.reprocessed_from) + " is " + to_string(src->state) + ", not done");
    if (src->wafer_id != d.wafer_id || src->kind != d.kind)
      return invalid("reprocessed_from", "measurement " + std::to_string(*d.reprocessed_from) + " is a " + to_string(src->kind) +
                                             " of wafer '" + src->wafer_id + "', not a " + to_string(d.kind) + " of '" + d.wafer_id + "'");
  }
  Stmt s(db_,
         "INSERT INTO measurements(wafer_id, lot, slot, kind, recipe_name, recipe_version, calibration_id, state, "
         "started_unix_ms, pre_id, reprocessed_from) VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, 'running', ?8, ?9, ?10)");
  s.bind(1, d.wafer_id).bind(2, d.lot).bind(3, std::int64_t{d.slot}).bind(4, std::string(to_string(d.kind))).bind(5, d.recipe_name);
  s.bind(6, std::int64_t{d.recipe_version}).bind(7, d.calibration_id).bind(8, d.started_unix_ms).bind(9, d.pre_id);
  s.bind(10, d.reprocessed_from);
  const int rc = s.step();  // autocommit: one statement, one transaction
  if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "begin measurement");
  return static_cast<std::int64_t>(sqlite3_last_insert_rowid(db_));
}

namespace {

// What a finished measurement's row may hold: a judgement, finite metrics.
Status check_finished_record(const MeasurementRecord& f) {
  const std::pair<const char*, const std::optional<double>*> metrics[] = {
      {"stress_mean_mpa", &f.stress_mean_mpa}, {"stress_x_center_mpa", &f.stress_x_center_mpa},
      {"stress_y_center_mpa", &f.stress_y_center_mpa}, {"bow_um", &f.bow_um},
      {"warp_um", &f.warp_um}, {"radius_m", &f.radius_m}};
  for (const auto& [field, value] : metrics)
    if (*value && !std::isfinite(**value)) return invalid(field, "is not finite");
  if (f.finished_unix_ms < 0) return invalid("finished_unix_ms", "must not be negative");
  return Status::Ok();
}

}  // namespace

Expected<FinishOutcome> Store::finish_measurement(std::int64_t id,
                                                  const std::function<Status(const fs::path& dir)>& fill,
                                                  const MeasurementRecord& f) {
  PMD_TRY(check_finished_record(f));
  if (!fill) return invalid("fill", "no function given");

  {
    std::lock_guard lock(mu_);
    PMD_TRY_ASSIGN(const MeasurementRecord row, get_locked(id));
    if (row.state != RecordState::kRunning)
      return invalid("id", "measurement " + std::to_string(id) + " is " + to_string(row.state) + ", not running");
    if (!finishing_.insert(id).second)
      return Error{ErrorCode::kBusy, "id", "measurement " + std::to_string(id) + " is already being finished"};
  }
  struct Unmark {
    Store* s;
    std::int64_t id;
    ~Unmark() {
      std::lock_guard lock(s->mu_);
      s->finishing_.erase(id);
    }
  } unmark{this, id};

  // The files, without the lock: queries go on while megabytes are written.
  const fs::path dir = result_dir(id);
  std::uint64_t bytes = 0;
  Status written = write_directory_atomic(dir, [&](const fs::path& tmp) -> Status {
    Status st;
    try {
      st = fill(tmp);
    } catch (const std::bad_alloc&) {
      st = Error{ErrorCode::kInternal, dir.string(), "out of memory while writing the result"};
    } catch (const std::exception& e) {
      st = Error{ErrorCode::kInternal, dir.string(), std::string("writing the result threw: ") + e.what()};
    }
    if (st.ok()) st = sync_tree(tmp, &bytes);
    // Asked here, while the partial files still hold the space they took.
    if (!st.ok()) return disk_full_or(st.error(), tmp, dir);
    return st;
  });
  if (!written.ok()) return disk_full_or(written.error(), dir.parent_path(), dir);

  // The files are durable under their name; now the row, in one transaction.
  std::lock_guard lock(mu_);
  auto discard = [&](Error e) -> Error {
    remove_dir_unseen(dir, "discard");
    return e;
  };
  {
    Txn t(db_, index_path_);
    if (Status st = t.begin(); !st.ok()) return discard(st.error());
    Stmt s(db_,
           "UPDATE measurements SET state = 'done', finished_unix_ms = ?2, stress_mean_mpa = ?3, "
           "stress_x_center_mpa = ?4, stress_y_center_mpa = ?5, bow_um = ?6, warp_um = ?7, radius_m = ?8, "
           "judgement = ?9, bytes = ?10 WHERE id = ?1 AND state = 'running'");
    s.bind(1, id).bind(2, f.finished_unix_ms ? f.finished_unix_ms : now_unix_ms());
    s.bind(3, f.stress_mean_mpa).bind(4, f.stress_x_center_mpa).bind(5, f.stress_y_center_mpa);
    s.bind(6, f.bow_um).bind(7, f.warp_um).bind(8, f.radius_m).bind(9, std::string(to_string(f.judgement)));
    s.bind(10, static_cast<std::int64_t>(bytes));
    const int rc = s.step();
    if (rc != SQLITE_DONE) return discard(db_error(db_, index_path_, rc, "mark measurement done"));
    if (sqlite3_changes(db_) == 0)
      return discard(invalid("id", "measurement " + std::to_string(id) +
                                       " was failed or aborted while its files were written; they are discarded"));
    if (Status st = t.commit(); !st.ok()) return discard(st.error());
  }
  FinishOutcome out;
  // The measurement is done whatever the quota does; a purge that fails
  // leaves rows "done" with their files, and is retried after the next one.
  (void)enforce_quota(id, &out);
  return out;
}

Status Store::enforce_quota(std::int64_t keep_id, FinishOutcome* out) {
  if (options_.quota_bytes == 0) return Status::Ok();
  std::uint64_t total = 0;
  {
    Stmt s(db_, "SELECT COALESCE(SUM(bytes), 0) FROM measurements WHERE state = 'done'");
    const int rc = s.step();
    if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "sum result bytes");
    total = static_cast<std::uint64_t>(s.i64(0));
  }
  if (total <= options_.quota_bytes) return Status::Ok();
  std::vector<std::int64_t> victims;
  {
    // Oldest first; a pre stays while a post that is running or done refers
    // to it (the post's stress is relative to it), and a measurement stays
    // while a reprocessing of it runs (its frames are being read).
    Stmt s(db_,
           "SELECT m.id, m.bytes FROM measurements m WHERE m.state = 'done' AND m.id != ?1 AND NOT EXISTS "
           "(SELECT 1 FROM measurements p WHERE p.pre_id = m.id AND p.state IN ('running', 'done')) AND NOT EXISTS "
           "(SELECT 1 FROM measurements r WHERE r.reprocessed_from = m.id AND r.state = 'running') "
           "ORDER BY m.id");
    s.bind(1, keep_id);
    int rc = SQLITE_DONE;
    while (total > options_.quota_bytes && (rc = s.step()) == SQLITE_ROW) {
      victims.push_back(s.i64(0));
      total -= std::min<std::uint64_t>(total, static_cast<std::uint64_t>(s.i64(1)));
    }
    if (total > options_.quota_bytes && rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "choose purges");
  }
  out->over_quota = total > options_.quota_bytes;
  if (victims.empty()) return Status::Ok();
  {
    // Rows first: a crash before the files are gone leaves directories
    // without a done row, which recovery removes. The other order would
    // leave "done" rows without files.
    Txn t(db_, index_path_);
    PMD_TRY(t.begin());
    for (std::int64_t v : victims) {
      Stmt s(db_, "UPDATE measurements SET state = 'purged' WHERE id = ?1 AND state = 'done'");
      s.bind(1, v);
      const int rc = s.step();
      if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "mark purged");
    }
    PMD_TRY(t.commit());
  }
  for (std::int64_t v : victims) remove_dir_unseen(result_dir(v), "purge");
  out->purged = std::move(victims);
  return Status::Ok();
}

Status Store::fail_measurement(std::int64_t id, RecordState state, int error_code, const std::string& message) {
  if (state != RecordState::kFailed && state != RecordState::kAborted)
    return invalid("state", std::string("'") + to_string(state) + "' is not failed or aborted");
  std::string text = message.substr(0, kMaxErrorMessage);
  std::lock_guard lock(mu_);
  Stmt s(db_,
         "UPDATE measurements SET state = ?2, error_code = ?3, error_message = ?4, finished_unix_ms = ?5 "
         "WHERE id = ?1 AND state = 'running'");
  s.bind(1, id).bind(2, std::string(to_string(state))).bind(3, std::int64_t{error_code}).bind(4, text).bind(5, now_unix_ms());
  const int rc = s.step();
  if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "fail measurement");
  if (sqlite3_changes(db_) == 0) {
    PMD_TRY_ASSIGN(const MeasurementRecord row, get_locked(id));
    return invalid("id", "measurement " + std::to_string(id) + " is " + to_string(row.state) + ", not running");
  }
  return Status::Ok();
}

Expected<MeasurementRecord> Store::get_locked(std::int64_t id) {
  Stmt s(db_, "SELECT " PMD_MEASUREMENT_COLUMNS " FROM measurements WHERE id = ?1");
  s.bind(1, id);
  const int rc = s.step();
  if (rc == SQLITE_DONE) return Error{ErrorCode::kNotFound, "id", "no measurement " + std::to_string(id)};
  if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "read measurement");
  return read_row(s);
}

Expected<MeasurementRecord> Store::get(std::int64_t id) {
  std::lock_guard lock(mu_);
  return get_locked(id);
}

Expected<std::vector<MeasurementRecord>> Store::query(const MeasurementQuery& q) {
  if (q.wafer_id) PMD_TRY(validate_wafer_id(*q.wafer_id));
  if (q.lot) PMD_TRY(validate_lot(*q.lot));
  if (q.from_unix_ms && q.to_unix_ms && *q.to_unix_ms < *q.from_unix_ms)
    return invalid("to_unix_ms", "is before from_unix_ms");
  if (q.limit < 1 || q.limit > 10000) return invalid("limit", std::to_string(q.limit) + " is outside 1..10000");

  // Fixed SQL fragments; every value is a bound parameter.
  std::string sql = "SELECT " PMD_MEASUREMENT_COLUMNS " FROM measurements WHERE 1 = 1";
  if (q.wafer_id) sql += " AND wafer_id = ?";
  if (q.lot) sql += " AND lot = ?";
  if (q.state) sql += " AND state = ?";
  if (q.kind) sql += " AND kind = ?";
  if (q.recipe_name) sql += " AND recipe_name = ?";
  if (q.from_unix_ms) sql += " AND started_unix_ms >= ?";
  if (q.to_unix_ms) sql += " AND started_unix_ms < ?";
  if (q.before_id) sql += " AND id < ?";
  sql += " ORDER BY id DESC LIMIT ?";

  std::lock_guard lock(mu_);
  Stmt s(db_, sql.c_str());
  int i = 0;
  if (q.wafer_id) s.bind(++i, *q.wafer_id);
  if (q.lot) s.bind(++i, *q.lot);
  if (q.state) s.bind(++i, std::string(to_string(*q.state)));
  if (q.kind) s.bind(++i, std::string(to_string(*q.kind)));
  if (q.recipe_name) s.bind(++i, *q.recipe_name);
  if (q.from_unix_ms) s.bind(++i, *q.from_unix_ms);
  if (q.to_unix_ms) s.bind(++i, *q.to_unix_ms);
  if (q.before_id) s.bind(++i, *q.before_id);
  s.bind(++i, std::int64_t{q.limit});
  std::vector<MeasurementRecord> out;
  int rc;
  while ((rc = s.step()) == SQLITE_ROW) out.push_back(read_row(s));
  if (rc != SQLITE_DONE) return db_error(db_, index_path_, rc, "query measurements");
  return out;
}

Expected<std::optional<MeasurementRecord>> Store::latest_pre(const std::string& wafer_id) {
  PMD_TRY(validate_wafer_id(wafer_id));
  std::lock_guard lock(mu_);
  Stmt s(db_,
         "SELECT " PMD_MEASUREMENT_COLUMNS " FROM measurements "
         "WHERE wafer_id = ?1 AND kind = 'pre' AND state = 'done' ORDER BY id DESC LIMIT 1");
  s.bind(1, wafer_id);
  const int rc = s.step();
  if (rc == SQLITE_DONE) return std::optional<MeasurementRecord>();
  if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "find latest pre");
  return std::optional<MeasurementRecord>(read_row(s));
}

Expected<std::uint64_t> Store::used_bytes() {
  std::lock_guard lock(mu_);
  Stmt s(db_, "SELECT COALESCE(SUM(bytes), 0) FROM measurements WHERE state = 'done'");
  const int rc = s.step();
  if (rc != SQLITE_ROW) return db_error(db_, index_path_, rc, "sum result bytes");
  return static_cast<std::uint64_t>(s.i64(0));
}

fs::path Store::result_dir(std::int64_t id) const { return state_dir_ / "results" / std::to_string(id); }

fs::path Store::spool_dir(std::int64_t id) const { return state_dir_ / "results" / (".frames-" + std::to_string(id)); }

}  // namespace pmd::controller
