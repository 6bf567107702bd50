#include "controller/store.hpp"

#include "controller/store_sql.hpp"

namespace pmd::controller {

using namespace store_detail;

Expected<std::optional<Store::RequestIdRow>> Store::find_request_id(const std::string& key) {
  std::lock_guard lock(ix_->mu);
  Stmt s(ix_->db, "SELECT parameters, measurement_id FROM request_ids WHERE key = ?1");
  s.bind(1, key);
  const int rc = s.step();
  if (rc == SQLITE_DONE) return std::optional<RequestIdRow>();
  if (rc != SQLITE_ROW) return db_error(ix_->db, ix_->index_path, rc, "read request id");
  return std::optional<RequestIdRow>(RequestIdRow{s.text(0), s.i64(1)});
}

Status Store::remember_request_id(const std::string& key, const RequestIdRow& row, std::size_t keep) {
  std::lock_guard lock(ix_->mu);
  Txn t(ix_->db, ix_->index_path);
  PMD_TRY(t.begin());
  {
    Stmt s(ix_->db, "INSERT INTO request_ids(key, parameters, measurement_id, made_unix_ms) VALUES(?1, ?2, ?3, ?4) "
                    "ON CONFLICT(key) DO NOTHING");
    s.bind(1, key).bind(2, row.parameters).bind(3, row.measurement_id).bind(4, now_unix_ms());
    const int rc = s.step();
    if (rc != SQLITE_DONE) return db_error(ix_->db, ix_->index_path, rc, "store request id");
  }
  {
    // rowid grows with each insert: the oldest are the smallest.
    Stmt s(ix_->db, "DELETE FROM request_ids WHERE rowid <= (SELECT rowid FROM request_ids ORDER BY rowid DESC LIMIT 1 OFFSET ?1)");
    s.bind(1, static_cast<std::int64_t>(keep));
    const int rc = s.step();
    if (rc != SQLITE_DONE) return db_error(ix_->db, ix_->index_path, rc, "forget old request ids");
  }
  return t.commit();
}

}  // namespace pmd::controller
