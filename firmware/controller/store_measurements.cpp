#include "controller/store.hpp"

#include "controller/store_sql.hpp"

namespace pmd::controller {

using namespace store_detail;

// --- measurements

Expected<std::int64_t> MeasurementIndex::begin_measurement(MeasurementRecord d) {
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

  std::lock_guard lock(ix_.mu);
  {
    Stmt s(ix_.db,
           "SELECT r.deleted_unix_ms FROM recipe_versions v JOIN recipes r ON r.name = v.name "
           "WHERE v.name = ?1 AND v.version = ?2");
    s.bind(1, d.recipe_name).bind(2, std::int64_t{d.recipe_version});
    const int rc = s.step();
    if (rc == SQLITE_DONE)
      return invalid("recipe_version", "recipe '" + d.recipe_name + "' has no version " +
                                           std::to_string(d.recipe_version));
    if (rc != SQLITE_ROW) return db_error(ix_.db, ix_.index_path, rc, "check recipe");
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
  Stmt s(ix_.db,
         "INSERT INTO measurements(wafer_id, lot, slot, kind, recipe_name, recipe_version, calibration_id, state, "
         "started_unix_ms, pre_id, reprocessed_from) VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, 'running', ?8, ?9, ?10)");
  s.bind(1, d.wafer_id).bind(2, d.lot).bind(3, std::int64_t{d.slot}).bind(4, std::string(to_string(d.kind))).bind(5, d.recipe_name);
  s.bind(6, std::int64_t{d.recipe_version}).bind(7, d.calibration_id).bind(8, d.started_unix_ms).bind(9, d.pre_id);
  s.bind(10, d.reprocessed_from);
  const int rc = s.step();  // autocommit: one statement, one transaction
  if (rc != SQLITE_DONE) return db_error(ix_.db, ix_.index_path, rc, "begin measurement");
  return static_cast<std::int64_t>(sqlite3_last_insert_rowid(ix_.db));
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

Expected<FinishOutcome> MeasurementIndex::finish_measurement(std::int64_t id,
                                                  const std::function<Status(const fs::path& dir)>& fill,
                                                  const MeasurementRecord& f) {
  PMD_TRY(check_finished_record(f));
  if (!fill) return invalid("fill", "no function given");

  {
    std::lock_guard lock(ix_.mu);
    PMD_TRY_ASSIGN(const MeasurementRecord row, get_locked(id));
    if (row.state != RecordState::kRunning)
      return invalid("id", "measurement " + std::to_string(id) + " is " + to_string(row.state) + ", not running");
    if (!finishing_.insert(id).second)
      return Error{ErrorCode::kBusy, "id", "measurement " + std::to_string(id) + " is already being finished"};
  }
  struct Unmark {
    MeasurementIndex* s;
    std::int64_t id;
    ~Unmark() {
      std::lock_guard lock(s->ix_.mu);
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
  std::lock_guard lock(ix_.mu);
  auto discard = [&](Error e) -> Error {
    remove_dir_unseen(dir, "discard");
    return e;
  };
  {
    Txn t(ix_.db, ix_.index_path);
    if (Status st = t.begin(); !st.ok()) return discard(st.error());
    Stmt s(ix_.db,
           "UPDATE measurements SET state = 'done', finished_unix_ms = ?2, stress_mean_mpa = ?3, "
           "stress_x_center_mpa = ?4, stress_y_center_mpa = ?5, bow_um = ?6, warp_um = ?7, radius_m = ?8, "
           "judgement = ?9, bytes = ?10 WHERE id = ?1 AND state = 'running'");
    s.bind(1, id).bind(2, f.finished_unix_ms ? f.finished_unix_ms : now_unix_ms());
    s.bind(3, f.stress_mean_mpa).bind(4, f.stress_x_center_mpa).bind(5, f.stress_y_center_mpa);
    s.bind(6, f.bow_um).bind(7, f.warp_um).bind(8, f.radius_m).bind(9, std::string(to_string(f.judgement)));
    s.bind(10, static_cast<std::int64_t>(bytes));
    const int rc = s.step();
    if (rc != SQLITE_DONE) return discard(db_error(ix_.db, ix_.index_path, rc, "mark measurement done"));
    if (sqlite3_changes(ix_.db) == 0)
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

Status MeasurementIndex::enforce_quota(std::int64_t keep_id, FinishOutcome* out) {
  if (ix_.options.quota_bytes == 0) return Status::Ok();
  std::uint64_t total = 0;
  {
    Stmt s(ix_.db, "SELECT COALESCE(SUM(bytes), 0) FROM measurements WHERE state = 'done'");
    const int rc = s.step();
    if (rc != SQLITE_ROW) return db_error(ix_.db, ix_.index_path, rc, "sum result bytes");
    total = static_cast<std::uint64_t>(s.i64(0));
  }
  if (total <= ix_.options.quota_bytes) return Status::Ok();
  std::vector<std::int64_t> victims;
  {
    // Oldest first; a pre stays while a post that is running or done refers
    // to it (the post's stress is relative to it), and a measurement stays
    // while a reprocessing of it runs (its frames are being read).
    Stmt s(ix_.db,
           "SELECT m.id, m.bytes FROM measurements m WHERE m.state = 'done' AND m.id != ?1 AND NOT EXISTS "
           "(SELECT 1 FROM measurements p WHERE p.pre_id = m.id AND p.state IN ('running', 'done')) AND NOT EXISTS "
           "(SELECT 1 FROM measurements r WHERE r.reprocessed_from = m.id AND r.state = 'running') "
           "ORDER BY m.id");
    s.bind(1, keep_id);
    int rc = SQLITE_DONE;
    while (total > ix_.options.quota_bytes && (rc = s.step()) == SQLITE_ROW) {
      victims.push_back(s.i64(0));
      total -= std::min<std::uint64_t>(total, static_cast<std::uint64_t>(s.i64(1)));
    }
    if (total > ix_.options.quota_bytes && rc != SQLITE_DONE) return db_error(ix_.db, ix_.index_path, rc, "choose purges");
  }
  out->over_quota = total > ix_.options.quota_bytes;
  if (victims.empty()) return Status::Ok();
  {
    // Rows first: a crash before the files are gone leaves directories
    // without a done row, which recovery removes. The other order would
    // leave "done" rows without files.
    Txn t(ix_.db, ix_.index_path);
    PMD_TRY(t.begin());
    for (std::int64_t v : victims) {
      Stmt s(ix_.db, "UPDATE measurements SET state = 'purged' WHERE id = ?1 AND state = 'done'");
      s.bind(1, v);
      const int rc = s.step();
      if (rc != SQLITE_DONE) return db_error(ix_.db, ix_.index_path, rc, "mark purged");
    }
    PMD_TRY(t.commit());
  }
  for (std::int64_t v : victims) remove_dir_unseen(result_dir(v), "purge");
  out->purged = std::move(victims);
  return Status::Ok();
}

Status MeasurementIndex::fail_measurement(std::int64_t id, RecordState state, int error_code, const std::string& message) {
  if (state != RecordState::kFailed && state != RecordState::kAborted)
    return invalid("state", std::string("'") + to_string(state) + "' is not failed or aborted");
  std::string text = message.substr(0, kMaxErrorMessage);
  std::lock_guard lock(ix_.mu);
  Stmt s(ix_.db,
         "UPDATE measurements SET state = ?2, error_code = ?3, error_message = ?4, finished_unix_ms = ?5 "
         "WHERE id = ?1 AND state = 'running'");
  s.bind(1, id).bind(2, std::string(to_string(state))).bind(3, std::int64_t{error_code}).bind(4, text).bind(5, now_unix_ms());
  const int rc = s.step();
  if (rc != SQLITE_DONE) return db_error(ix_.db, ix_.index_path, rc, "fail measurement");
  if (sqlite3_changes(ix_.db) == 0) {
    PMD_TRY_ASSIGN(const MeasurementRecord row, get_locked(id));
    return invalid("id", "measurement " + std::to_string(id) + " is " + to_string(row.state) + ", not running");
  }
  return Status::Ok();
}

Expected<MeasurementRecord> MeasurementIndex::get_locked(std::int64_t id) {
  Stmt s(ix_.db, "SELECT " PMD_MEASUREMENT_COLUMNS " FROM measurements WHERE id = ?1");
  s.bind(1, id);
  const int rc = s.step();
  if (rc == SQLITE_DONE) return Error{ErrorCode::kNotFound, "id", "no measurement " + std::to_string(id)};
  if (rc != SQLITE_ROW) return db_error(ix_.db, ix_.index_path, rc, "read measurement");
  return read_row(s);
}

Expected<MeasurementRecord> MeasurementIndex::get(std::int64_t id) {
  std::lock_guard lock(ix_.mu);
  return get_locked(id);
}

Expected<std::vector<MeasurementRecord>> MeasurementIndex::query(const MeasurementQuery& q) {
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

  std::lock_guard lock(ix_.mu);
  Stmt s(ix_.db, sql.c_str());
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
  if (rc != SQLITE_DONE) return db_error(ix_.db, ix_.index_path, rc, "query measurements");
  return out;
}

Expected<std::optional<MeasurementRecord>> MeasurementIndex::latest_pre(const std::string& wafer_id) {
  PMD_TRY(validate_wafer_id(wafer_id));
  std::lock_guard lock(ix_.mu);
  Stmt s(ix_.db,
         "SELECT " PMD_MEASUREMENT_COLUMNS " FROM measurements "
         "WHERE wafer_id = ?1 AND kind = 'pre' AND state = 'done' ORDER BY id DESC LIMIT 1");
  s.bind(1, wafer_id);
  const int rc = s.step();
  if (rc == SQLITE_DONE) return std::optional<MeasurementRecord>();
  if (rc != SQLITE_ROW) return db_error(ix_.db, ix_.index_path, rc, "find latest pre");
  return std::optional<MeasurementRecord>(read_row(s));
}

Expected<std::uint64_t> MeasurementIndex::used_bytes() {
  std::lock_guard lock(ix_.mu);
  Stmt s(ix_.db, "SELECT COALESCE(SUM(bytes), 0) FROM measurements WHERE state = 'done'");
  const int rc = s.step();
  if (rc != SQLITE_ROW) return db_error(ix_.db, ix_.index_path, rc, "sum result bytes");
  return static_cast<std::uint64_t>(s.i64(0));
}

fs::path MeasurementIndex::result_dir(std::int64_t id) const { return ix_.state_dir / "results" / std::to_string(id); }

fs::path MeasurementIndex::spool_dir(std::int64_t id) const { return ix_.state_dir / "results" / (".frames-" + std::to_string(id)); }

}  // namespace pmd::controller
