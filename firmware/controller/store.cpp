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

#include "controller/store_sql.hpp"
#include "dataset/files.hpp"
#include "json/json_fields.hpp"

namespace pmd::controller {

namespace fs = std::filesystem;

using namespace store_detail;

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

Store::Store(fs::path state_dir, StoreOptions options) : ix_(std::make_unique<StoreIndex>()) {
  ix_->state_dir = std::move(state_dir);
  ix_->index_path = ix_->state_dir / "index.sqlite";
  ix_->options = options;
  recipes_ = std::make_unique<RecipeStore>(*ix_);
  measurements_ = std::make_unique<MeasurementIndex>(*ix_);
}

Store::~Store() {
  if (ix_->db) sqlite3_close_v2(ix_->db);
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

// The public calls, each the recipe store's or the measurement index's.
Expected<int> Store::put_recipe(const std::string& name, const std::string& json_text) { return recipes_->put_recipe(name, json_text); }
Expected<RecipeVersion> Store::get_recipe(const std::string& name, std::optional<int> version) { return recipes_->get_recipe(name, version); }
Expected<std::vector<RecipeVersion>> Store::list_recipes() { return recipes_->list_recipes(); }
Status Store::delete_recipe(const std::string& name) { return recipes_->delete_recipe(name); }
Expected<std::int64_t> Store::begin_measurement(MeasurementRecord draft) { return measurements_->begin_measurement(std::move(draft)); }
Expected<FinishOutcome> Store::finish_measurement(std::int64_t id, const std::function<Status(const fs::path& dir)>& fill,
                                                  const MeasurementRecord& final_fields) {
  return measurements_->finish_measurement(id, fill, final_fields);
}
Status Store::fail_measurement(std::int64_t id, RecordState state, int error_code, const std::string& message) {
  return measurements_->fail_measurement(id, state, error_code, message);
}
Expected<MeasurementRecord> Store::get(std::int64_t id) { return measurements_->get(id); }
Expected<std::vector<MeasurementRecord>> Store::query(const MeasurementQuery& q) { return measurements_->query(q); }
Expected<std::optional<MeasurementRecord>> Store::latest_pre(const std::string& wafer_id) { return measurements_->latest_pre(wafer_id); }
fs::path Store::result_dir(std::int64_t id) const { return measurements_->result_dir(id); }
fs::path Store::spool_dir(std::int64_t id) const { return measurements_->spool_dir(id); }
Expected<std::uint64_t> Store::used_bytes() { return measurements_->used_bytes(); }
void Store::set_quota(std::uint64_t bytes) {
  std::lock_guard lock(ix_->mu);  // enforce_quota reads it under the same lock
  ix_->options.quota_bytes = bytes;
}
const fs::path& Store::state_dir() const { return ix_->state_dir; }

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
  for (const auto& e : fs::directory_iterator(ix_->state_dir / "results", ec))
    if (is_decimal(e.path().filename().string())) ++results;
  for (const auto& dir : fs::directory_iterator(ix_->state_dir / "recipes", ec))
    for (const auto& f : fs::directory_iterator(dir.path(), ec))
      if (f.path().extension() == ".json") ++recipes;
  if (results + recipes == 0) return Status::Ok();
  return Error{ErrorCode::kNotFound, ix_->index_path.string(),
               how + ", but the state directory holds " + std::to_string(results) + " results and " +
                   std::to_string(recipes) + " recipe versions; restore the index from a backup"};
}

Status Store::init() {
  std::error_code ec;
  PMD_TRY(make_dir_durable(ix_->state_dir));
  PMD_TRY(lock_state_dir());
  const fs::path results = ix_->state_dir / "results";
  if (!fs::exists(ix_->index_path, ec)) PMD_TRY(refuse_new_index_over_stored_files("missing"));
  PMD_TRY(make_dir_durable(results));
  PMD_TRY(make_dir_durable(ix_->state_dir / "recipes"));
  PMD_TRY(open_index());
  PMD_TRY(migrate_schema());
  PMD_TRY(recover());
  FinishOutcome quota;
  PMD_TRY(measurements_->enforce_quota(-1, &quota));
  recovery_.purged = std::move(quota.purged);
  return Status::Ok();
}

Status Store::lock_state_dir() {
  // Two daemons on one state directory would each "recover" the other's
  // running measurement; the kernel drops the lock when a process dies.
  const fs::path lock_path = ix_->state_dir / "lock";
  lock_fd_ = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd_ < 0) return io_error(lock_path, "cannot open", errno);
  if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    if (err == EWOULDBLOCK)
      return Error{ErrorCode::kBusy, ix_->state_dir.string(), "state directory is in use by another store (pmdd running?)"};
    return io_error(lock_path, "cannot lock", err);
  }
  return Status::Ok();
}

// The index opened in WAL mode with full sync, and checked: a file that is
// not a database, or whose pages are damaged, is refused here.
Status Store::open_index() {
  int rc = sqlite3_open_v2(ix_->index_path.c_str(), &ix_->db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX,
                           nullptr);
  if (rc != SQLITE_OK) return db_error(ix_->db, ix_->index_path, rc, "cannot open");
  sqlite3_extended_result_codes(ix_->db, 1);
  sqlite3_busy_timeout(ix_->db, 5000);

  // The first statement reads the header: a file that is not a database
  // fails here (SQLITE_NOTADB), before anything could write to it.
  {
    Stmt s(ix_->db, "PRAGMA journal_mode=WAL");
    rc = s.step();
    if (rc != SQLITE_ROW) return db_error(ix_->db, ix_->index_path, rc, "set WAL mode");
    if (s.text(0) != "wal")
      return Error{ErrorCode::kIo, ix_->index_path.string(), "cannot use WAL mode (journal_mode is " + s.text(0) + ")"};
  }
  for (const char* pragma : {"PRAGMA synchronous=FULL", "PRAGMA foreign_keys=ON"}) {
    rc = sqlite3_exec(ix_->db, pragma, nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(ix_->db, ix_->index_path, rc, pragma);
  }
  {
    // A header that parses does not mean the pages do.
    Stmt s(ix_->db, "PRAGMA quick_check");
    rc = s.step();
    if (rc != SQLITE_ROW) return db_error(ix_->db, ix_->index_path, rc, "quick_check");
    if (std::string first = s.text(0); first != "ok") {
      std::replace(first.begin(), first.end(), '\n', ' ');  // the one line a tool prints
      return Error{ErrorCode::kFormat, ix_->index_path.string(),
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
    Stmt s(ix_->db, "PRAGMA user_version");
    rc = s.step();
    if (rc != SQLITE_ROW) return db_error(ix_->db, ix_->index_path, rc, "read schema version");
    version = s.i32(0);
  }
  if (version > kSchemaVersion)
    return Error{ErrorCode::kFormat, ix_->index_path.string(),
                 "schema version " + std::to_string(version) + " is newer than this pmdd's (" +
                     std::to_string(kSchemaVersion) + ")"};
  if (version == 0) PMD_TRY(refuse_new_index_over_stored_files("empty (no schema)"));
  if (version < kSchemaVersion) {
    Txn t(ix_->db, ix_->index_path);
    PMD_TRY(t.begin());
    // A version-1 index gains the column in place; CREATE ... IF NOT EXISTS
    // then leaves its tables as they are.
    if (version == 1) {
      rc = sqlite3_exec(ix_->db, "ALTER TABLE measurements ADD COLUMN reprocessed_from INTEGER REFERENCES measurements(id)", nullptr,
                        nullptr, nullptr);
      if (rc != SQLITE_OK) return db_error(ix_->db, ix_->index_path, rc, "upgrade schema 1 to 2");
    }
    rc = sqlite3_exec(ix_->db, kSchema, nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(ix_->db, ix_->index_path, rc, "create schema");
    rc = sqlite3_exec(ix_->db, ("PRAGMA user_version=" + std::to_string(kSchemaVersion)).c_str(), nullptr, nullptr, nullptr);
    if (rc != SQLITE_OK) return db_error(ix_->db, ix_->index_path, rc, "set schema version");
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
    Txn t(ix_->db, ix_->index_path);
    PMD_TRY(t.begin());
    {
      Stmt s(ix_->db, "SELECT id FROM measurements WHERE state = 'running' ORDER BY id");
      int rc;
      while ((rc = s.step()) == SQLITE_ROW) recovery_.aborted.push_back(s.i64(0));
      if (rc != SQLITE_DONE) return db_error(ix_->db, ix_->index_path, rc, "find running measurements");
    }
    {
      Stmt s(ix_->db,
             "UPDATE measurements SET state = 'aborted', error_code = ?1, finished_unix_ms = ?2, "
             "error_message = 'interrupted: pmdd stopped while this measurement was running' "
             "WHERE state = 'running'");
      s.bind(1, static_cast<std::int64_t>(ix_->options.interrupted_error_code)).bind(2, now);
      const int rc = s.step();
      if (rc != SQLITE_DONE) return db_error(ix_->db, ix_->index_path, rc, "abort interrupted measurements");
    }
    {
      Stmt s(ix_->db, "SELECT id FROM measurements WHERE state = 'done'");
      int rc;
      while ((rc = s.step()) == SQLITE_ROW) done.insert(s.i64(0));
      if (rc != SQLITE_DONE) return db_error(ix_->db, ix_->index_path, rc, "list done measurements");
    }
    PMD_TRY(t.commit());
  }
  return Status::Ok();
}

Status Store::recover_results(const std::set<std::int64_t>& done) {
  // results/ is the store's alone: anything but a done row's directory is a
  // temporary, a rename whose row never committed, or a cut-short removal.
  const fs::path results = ix_->state_dir / "results";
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
    Txn t(ix_->db, ix_->index_path);
    PMD_TRY(t.begin());
    for (std::int64_t id : recovery_.missing) {
      Stmt s(ix_->db,
             "UPDATE measurements SET state = 'purged', error_message = 'result directory missing at open' "
             "WHERE id = ?1");
      s.bind(1, id);
      const int rc = s.step();
      if (rc != SQLITE_DONE) return db_error(ix_->db, ix_->index_path, rc, "mark missing results");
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
    Stmt s(ix_->db, "SELECT name, version FROM recipe_versions");
    int rc;
    while ((rc = s.step()) == SQLITE_ROW) versions.insert({s.text(0), s.i32(1)});
    if (rc != SQLITE_DONE) return db_error(ix_->db, ix_->index_path, rc, "list recipe versions");
  }
  for (const auto& dir : fs::directory_iterator(ix_->state_dir / "recipes", ec)) {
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

}  // namespace pmd::controller
