#include "controller/store.hpp"

#include "controller/store_sql.hpp"

namespace pmd::controller {

using namespace store_detail;

// --- recipes

Expected<std::optional<RecipeVersion>> RecipeStore::latest_locked(const std::string& name, bool* deleted) {
  *deleted = false;
  Stmt s(ix_.db,
         "SELECT r.deleted_unix_ms, v.version, v.created_unix_ms, v.bytes FROM recipes r "
         "JOIN recipe_versions v ON v.name = r.name WHERE r.name = ?1 ORDER BY v.version DESC LIMIT 1");
  s.bind(1, name);
  const int rc = s.step();
  if (rc == SQLITE_DONE) return std::optional<RecipeVersion>();
  if (rc != SQLITE_ROW) return db_error(ix_.db, ix_.index_path, rc, "read recipe");
  *deleted = !s.null(0);
  RecipeVersion v{name, s.i32(1), {}, s.i64(2)};
  const auto bytes = static_cast<std::uint64_t>(s.i64(3));
  const fs::path file = recipe_file(ix_.state_dir, name, v.version);
  PMD_TRY_ASSIGN(v.json_text, read_text(file));
  if (v.json_text.size() != bytes)
    return Error{ErrorCode::kFormat, file.string(),
                 "holds " + std::to_string(v.json_text.size()) + " bytes, the index says " + std::to_string(bytes)};
  return std::optional<RecipeVersion>(std::move(v));
}

Expected<int> RecipeStore::put_recipe(const std::string& name, const std::string& json_text) {
  PMD_TRY(validate_recipe_name(name, "name"));
  if (json_text.empty() || json_text.size() > kMaxRecipeBytes)
    return invalid("json_text", "size " + std::to_string(json_text.size()) + " bytes is outside 1.." +
                                    std::to_string(kMaxRecipeBytes));
  PMD_TRY(jf::parse_json_text(json_text, "json_text"));

  std::lock_guard lock(ix_.mu);
  bool deleted = false;
  PMD_TRY_ASSIGN(const auto latest, latest_locked(name, &deleted));
  if (latest && !deleted && latest->json_text == json_text) return latest->version;
  const int version = latest ? latest->version + 1 : 1;

  // The file first, durable; then the row. A crash between leaves a file
  // without a row, which recovery removes and the next put would replace.
  const fs::path file = recipe_file(ix_.state_dir, name, version);
  PMD_TRY(make_dir_durable(file.parent_path()));
  PMD_TRY(write_text_atomic(file, json_text));
  auto undo = [&](Error e) -> Error {
    std::error_code ec;
    fs::remove(file, ec);
    return e;
  };
  Txn t(ix_.db, ix_.index_path);
  if (Status st = t.begin(); !st.ok()) return undo(st.error());
  {
    Stmt s(ix_.db,
           "INSERT INTO recipes(name, deleted_unix_ms) VALUES(?1, NULL) "
           "ON CONFLICT(name) DO UPDATE SET deleted_unix_ms = NULL");
    s.bind(1, name);
    const int rc = s.step();
    if (rc != SQLITE_DONE) return undo(db_error(ix_.db, ix_.index_path, rc, "store recipe"));
  }
  {
    Stmt s(ix_.db, "INSERT INTO recipe_versions(name, version, created_unix_ms, bytes) VALUES(?1, ?2, ?3, ?4)");
    s.bind(1, name).bind(2, std::int64_t{version}).bind(3, now_unix_ms()).bind(4, static_cast<std::int64_t>(json_text.size()));
    const int rc = s.step();
    if (rc != SQLITE_DONE) return undo(db_error(ix_.db, ix_.index_path, rc, "store recipe version"));
  }
  if (Status st = t.commit(); !st.ok()) return undo(st.error());
  return version;
}

Expected<RecipeVersion> RecipeStore::get_recipe(const std::string& name, std::optional<int> version) {
  PMD_TRY(validate_recipe_name(name, "name"));
  std::lock_guard lock(ix_.mu);
  if (!version) {
    bool deleted = false;
    PMD_TRY_ASSIGN(auto latest, latest_locked(name, &deleted));
    if (!latest) return Error{ErrorCode::kNotFound, "name", "no recipe '" + name + "'"};
    if (deleted)
      return Error{ErrorCode::kNotFound, "name",
                   "recipe '" + name + "' was deleted (its versions stay readable by number)"};
    return std::move(*latest);
  }
  Stmt s(ix_.db, "SELECT created_unix_ms, bytes FROM recipe_versions WHERE name = ?1 AND version = ?2");
  s.bind(1, name).bind(2, std::int64_t{*version});
  const int rc = s.step();
  if (rc == SQLITE_DONE)
    return Error{ErrorCode::kNotFound, "version", "recipe '" + name + "' has no version " + std::to_string(*version)};
  if (rc != SQLITE_ROW) return db_error(ix_.db, ix_.index_path, rc, "read recipe version");
  RecipeVersion v{name, *version, {}, s.i64(0)};
  const auto bytes = static_cast<std::uint64_t>(s.i64(1));
  const fs::path file = recipe_file(ix_.state_dir, name, *version);
  PMD_TRY_ASSIGN(v.json_text, read_text(file));
  if (v.json_text.size() != bytes)
    return Error{ErrorCode::kFormat, file.string(),
                 "holds " + std::to_string(v.json_text.size()) + " bytes, the index says " + std::to_string(bytes)};
  return v;
}

Expected<std::vector<RecipeVersion>> RecipeStore::list_recipes() {
  std::vector<std::string> names;
  {
    std::lock_guard lock(ix_.mu);
    Stmt s(ix_.db, "SELECT name FROM recipes WHERE deleted_unix_ms IS NULL ORDER BY name");
    int rc;
    while ((rc = s.step()) == SQLITE_ROW) names.push_back(s.text(0));
    if (rc != SQLITE_DONE) return db_error(ix_.db, ix_.index_path, rc, "list recipes");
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

Status RecipeStore::delete_recipe(const std::string& name) {
  PMD_TRY(validate_recipe_name(name, "name"));
  std::lock_guard lock(ix_.mu);
  Stmt s(ix_.db, "UPDATE recipes SET deleted_unix_ms = ?2 WHERE name = ?1 AND deleted_unix_ms IS NULL");
  s.bind(1, name).bind(2, now_unix_ms());
  const int rc = s.step();
  if (rc != SQLITE_DONE) return db_error(ix_.db, ix_.index_path, rc, "delete recipe");
  if (sqlite3_changes(ix_.db) == 0) return Error{ErrorCode::kNotFound, "name", "no recipe '" + name + "' to delete"};
  return Status::Ok();
}

}  // namespace pmd::controller
