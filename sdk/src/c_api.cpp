// The C API (pmd.h) over pmd::Client: every entry point catches everything
// and leaves its error in the calling thread's last error.
#include "pmd/pmd.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <new>
#include <string>

#include "pmd/client.hpp"
#include "pmd/protocol/errors.hpp"

struct pmd_client {
  std::unique_ptr<pmd::Client> client;
};

struct pmd_transfer {
  pmd::v1::MapEncoding encoding;
  std::uint32_t chunk_bytes = 0;
  pmd::Transfer transfer;
  std::int64_t id = 0;  // the map it is of, once started
  std::string name;
};

struct pmd_frames_transfer {
  std::uint32_t chunk_bytes = 0;
  pmd::FramesTransfer transfer;
  std::int64_t id = 0;  // the measurement it is of, once started
  bool started = false;
};

namespace {

thread_local pmd_error g_error{};

// A short text into (buf, capacity), NUL-terminated and truncated; no-op
// for a NULL buffer. copy() for the structs' char arrays.
void put_short(const std::string& text, char* buf, size_t capacity) {
  if (buf == nullptr || capacity == 0) return;
  const std::size_t n = std::min(text.size(), capacity - 1);
  std::memcpy(buf, text.data(), n);
  buf[n] = 0;
}

template <std::size_t N>
void copy(char (&dst)[N], const std::string& src) {
  put_short(src, dst, N);
}

// The items of a list (repeated field or vector of strings), each after `sep`.
template <class List>
std::string joined(const List& items, const char* sep) {
  std::string out;
  for (const auto& i : items) out += (out.empty() ? "" : sep) + std::string(i);
  return out;
}

// An argument string that is not UTF-8 (every string of pmd.v1 must be):
// thrown by text() from anywhere in a call, answered by guarded().
struct NotUtf8 {
  std::string field;
  std::size_t at;
};

// A string argument: NULL is empty; one that is not UTF-8 is refused,
// naming `field`, before anything is sent.
std::string text(const char* s, const char* field) {
  if (s == nullptr) return {};
  const std::string_view v(s);
  if (const std::size_t at = pmd::protocol::invalid_utf8_at(v); at != std::string_view::npos) throw NotUtf8{field, at};
  return std::string(v);
}

int code_for(const pmd::RpcError& e) {
  switch (e.grpc_code) {
    case 0: return PMD_OK;
    case 1: return PMD_E_CANCELLED;
    case 3: case 11: return PMD_E_INVALID_ARGUMENT;
    case 4: return PMD_E_TIMEOUT;
    case 5: return PMD_E_NOT_FOUND;
    case 7: return PMD_E_PERMISSION;
    case 9: case 10: return PMD_E_REFUSED;
    case 12: return PMD_E_UNIMPLEMENTED;
    case 14: return e.has_detail ? PMD_E_HARDWARE : PMD_E_CONNECT;
    case 15: return PMD_E_DATA;
    case 16: return PMD_E_UNAUTHENTICATED;
    default: return PMD_E_INTERNAL;
  }
}

int set_ok() {
  g_error = pmd_error{};
  return PMD_OK;
}

int set_error(int code, const std::string& message, const std::string& field = {}) {
  g_error = pmd_error{};
  g_error.code = code;
  copy(g_error.field, field);
  copy(g_error.reason, message);
  copy(g_error.message, field.empty() ? message : field + ": " + message);
  return code;
}

int set_error(const pmd::RpcError& e) {
  g_error = pmd_error{};
  g_error.code = code_for(e);
  g_error.grpc_code = e.grpc_code;
  g_error.fault_code = e.fault_code;
  copy(g_error.fault_name, e.fault_name);
  copy(g_error.field, e.field);
  copy(g_error.reason, e.reason.empty() ? e.message : e.reason);
  copy(g_error.action, e.action);
  copy(g_error.message, e.describe());
  return g_error.code;
}

// Runs `f` (returning a pmd_code) with every exception turned into one.
template <class F>
int guarded(F&& f) noexcept {
  try {
    return f();
  } catch (const NotUtf8& e) {
    return set_error(PMD_E_INVALID_ARGUMENT, "is not UTF-8 (byte " + std::to_string(e.at) + " starts no character)", e.field);
  } catch (const std::bad_alloc&) {
    return set_error(PMD_E_INTERNAL, "out of memory");
  } catch (const std::exception& x) {
    try {
      return set_error(PMD_E_INTERNAL, x.what());
    } catch (...) {
      return PMD_E_INTERNAL;
    }
  } catch (...) {
    return set_error(PMD_E_INTERNAL, "unknown exception");
  }
}

void fill(const pmd::v1::Measurement& m, pmd_measurement* out) {
  *out = pmd_measurement{};
  const double nan = std::numeric_limits<double>::quiet_NaN();
  out->id = m.id();
  copy(out->wafer_id, m.wafer_id());
  copy(out->lot, m.lot());
  out->slot = m.slot();
  out->kind = m.kind();
  copy(out->recipe_name, m.recipe_name());
  out->recipe_version = m.recipe_version();
  out->state = m.state();
  copy(out->state_name, pmd::to_string(m.state()));
  out->error_code = m.error_code();
  copy(out->error_name, m.error_name());
  copy(out->error_message, m.error_message());
  out->started_unix_ms = m.started_unix_ms();
  out->finished_unix_ms = m.finished_unix_ms();
  out->has_stress = m.has_stress_mean_mpa() ? 1 : 0;
  out->stress_mean_mpa = m.has_stress_mean_mpa() ? m.stress_mean_mpa() : nan;
  out->stress_x_center_mpa = m.has_stress_x_center_mpa() ? m.stress_x_center_mpa() : nan;
  out->stress_y_center_mpa = m.has_stress_y_center_mpa() ? m.stress_y_center_mpa() : nan;
  out->has_shape = m.has_bow_um() ? 1 : 0;
  out->bow_um = m.has_bow_um() ? m.bow_um() : nan;
  out->warp_um = m.has_warp_um() ? m.warp_um() : nan;
  out->radius_m = m.has_radius_m() ? m.radius_m() : nan;
  out->judgement = m.judgement();
  out->pre_id = m.has_pre_id() ? m.pre_id() : 0;
}

bool no_client(const pmd_client* c) { return c == nullptr || !c->client; }

// The summary's entry for map `name`, or the error (NOT_FOUND naming "map").
int find_map(pmd_client* c, int64_t id, const std::string& name, pmd::v1::MapInfo* out) {
  auto s = c->client->summary(id);
  if (!s.ok()) return set_error(s.error());
  for (const auto& m : s->maps())
    if (m.name() == name) {
      *out = m;
      return PMD_OK;
    }
  std::vector<std::string> listed;
  for (const auto& m : s->maps()) listed.push_back(m.name());
  const std::string names = joined(listed, ", ");
  if (s->measurement().state() != pmd::v1::MEASUREMENT_STATE_DONE)
    return set_error(PMD_E_REFUSED, "measurement " + std::to_string(id) + " is " + pmd::to_string(s->measurement().state()) +
                                        ": it has no maps", "id");
  return set_error(PMD_E_NOT_FOUND, "measurement " + std::to_string(id) + " has no map \"" + name + "\" (it has: " + names + ")",
                   "map");
}

void fill_grid(const pmd::v1::MapInfo& m, pmd_map_grid* g) {
  if (g == nullptr) return;
  *g = pmd_map_grid{};
  g->x0_mm = m.grid().x0_mm();
  g->y0_mm = m.grid().y0_mm();
  g->dx_mm = m.grid().dx_mm();
  g->dy_mm = m.grid().dy_mm();
  g->nx = m.grid().nx();
  g->ny = m.grid().ny();
  copy(g->unit, m.unit());
}

// A text out into the caller's buffer (pmd.h: the rule of
// pmd_get_summary_json): NUL-terminated, *size_out its length.
int put_text(const std::string& text, char* buf, size_t capacity, size_t* size_out, const char* what) {
  if (size_out != nullptr) *size_out = text.size();
  if (buf == nullptr || capacity <= text.size())
    return set_error(PMD_E_BUFFER_TOO_SMALL, std::string(what) + " is " + std::to_string(text.size()) + " bytes and its NUL", "capacity");
  std::memcpy(buf, text.data(), text.size());
  buf[text.size()] = 0;
  return set_ok();
}

void fill(const pmd::v1::CalibrationInfo& c, pmd_calibration* out) {
  *out = pmd_calibration{};
  copy(out->id, c.id());
  copy(out->label, c.label());
  out->created_unix_ms = c.created_unix_ms();
  out->uploaded_unix_ms = c.uploaded_unix_ms();
  copy(out->camera, c.camera());
  copy(out->panel, c.panel());
  out->bytes = c.bytes();
  out->active = c.active() ? 1 : 0;
  out->verified = c.has_last_verification() ? 1 : 0;
  out->verification_passed = c.has_last_verification() && c.last_verification().passed() ? 1 : 0;
}

void fill(const pmd::v1::Event& e, pmd_event* out) {
  *out = pmd_event{};
  out->type = e.type();
  copy(out->type_name, pmd::to_string(e.type()));
  out->sequence = e.sequence();
  out->time_unix_ms = e.time_unix_ms();
  out->state = e.state();
  copy(out->state_name, pmd::to_string(e.state()));
  out->measurement_id = e.measurement_id();
  out->progress_percent = e.progress_percent();
  copy(out->step, e.step());
  copy(out->text, e.text());
  out->fault_code = e.fault().code();
  copy(out->fault_name, e.fault().name());
  out->lost = e.lost();
}

void fill(const pmd::v1::RecipeSummary& r, pmd_recipe_summary* out) {
  *out = pmd_recipe_summary{};
  copy(out->name, r.name());
  out->version = r.version();
  copy(out->description, r.description());
  out->kind = r.kind();
  out->wafer_diameter_mm = r.wafer_diameter_mm();
  out->created_unix_ms = r.created_unix_ms();
}

void fill(const pmd::v1::MapInfo& m, pmd_map_info* out) {
  *out = pmd_map_info{};
  copy(out->name, m.name());
  fill_grid(m, &out->grid);
  out->tiff_bytes = m.tiff_bytes();
}

// The listing rule of pmd.h (pmd_recipe_list): *count_out is how many
// there are, the first `capacity` go to out (each by fill(item, &out[i])),
// and more than fit is PMD_E_BUFFER_TOO_SMALL saying `how_many`.
template <class List, class Out>
int put_list(const List& items, Out* out, size_t capacity, size_t* count_out, const std::string& how_many) {
  const std::size_t total = static_cast<std::size_t>(items.size());
  if (count_out != nullptr) *count_out = total;
  const std::size_t n = out == nullptr ? 0 : std::min(capacity, total);
  std::size_t i = 0;
  for (auto it = items.begin(); i < n; ++it, ++i) fill(*it, &out[i]);
  if (n < total) return set_error(PMD_E_BUFFER_TOO_SMALL, how_many, "capacity");
  return set_ok();
}

// pmd_wait's ending: the record, and PMD_E_MEASUREMENT_FAILED with its
// fault when it did not end done.
int ended(const pmd::v1::Measurement& m, pmd_measurement* out) {
  if (out != nullptr) fill(m, out);
  if (m.state() == pmd::v1::MEASUREMENT_STATE_FAILED || m.state() == pmd::v1::MEASUREMENT_STATE_ABORTED) {
    set_error(PMD_E_MEASUREMENT_FAILED, "measurement " + std::to_string(m.id()) + " " + pmd::to_string(m.state()) + ": " +
                                            std::to_string(m.error_code()) + " " + m.error_name() + ": " + m.error_message());
    g_error.fault_code = m.error_code();
    copy(g_error.fault_name, m.error_name());
    return PMD_E_MEASUREMENT_FAILED;
  }
  return set_ok();
}

}  // namespace

extern "C" {

const char* pmd_version(void) { return pmd::sdk_version(); }

const char* pmd_strerror(int code) {
  switch (code) {
    case PMD_OK: return "ok";
    case PMD_E_INVALID_ARGUMENT: return "invalid argument";
    case PMD_E_CONNECT: return "cannot connect to pmdd";
    case PMD_E_UNAUTHENTICATED: return "not authenticated (no or a wrong token)";
    case PMD_E_PERMISSION: return "permission denied (the token's role is too low)";
    case PMD_E_NOT_FOUND: return "not found";
    case PMD_E_REFUSED: return "refused in the tool's state";
    case PMD_E_HARDWARE: return "hardware fault";
    case PMD_E_TIMEOUT: return "timed out";
    case PMD_E_BUFFER_TOO_SMALL: return "buffer too small";
    case PMD_E_UNIMPLEMENTED: return "not served by this pmdd";
    case PMD_E_DATA: return "data check failed";
    case PMD_E_CANCELLED: return "cancelled";
    case PMD_E_MEASUREMENT_FAILED: return "the measurement failed";
    case PMD_E_INTERNAL: return "internal error";
    default: return "unknown code";
  }
}

int pmd_last_error(pmd_error* out) {
  if (out == nullptr) return PMD_E_INVALID_ARGUMENT;
  *out = g_error;
  return PMD_OK;
}

const char* pmd_last_error_message(void) { return g_error.message; }

int pmd_connect(const char* target, const char* token, const char* tokens_file, const char* role, pmd_client** out) {
  return pmd_connect_tls(target, token, tokens_file, role, nullptr, nullptr, nullptr, out);
}

int pmd_connect_tls(const char* target, const char* token, const char* tokens_file, const char* role, const char* tls_cert_file,
                    const char* tls_fingerprint, const char* tls_server_name, pmd_client** out) {
  return guarded([&]() -> int {
    if (out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "out");
    *out = nullptr;
    pmd::ConnectOptions o;
    o.target = text(target, "target");
    o.token = text(token, "token");
    o.tokens_file = text(tokens_file, "tokens_file");
    o.role = text(role, "role");
    o.tls_cert_file = text(tls_cert_file, "tls_cert_file");
    o.tls_fingerprint = text(tls_fingerprint, "tls_fingerprint");
    if (tls_server_name != nullptr) o.tls_server_name = tls_server_name;
    auto c = pmd::Client::connect(o);
    if (!c.ok()) return set_error(c.error());
    *out = new pmd_client{std::move(*c)};
    return set_ok();
  });
}

void pmd_close(pmd_client* client) {
  try {
    delete client;
  } catch (...) {  // a destructor that throws: nothing to report it to
  }
}

int pmd_get_info(pmd_client* c, pmd_info* out) {
  return guarded([&]() -> int {
    if (no_client(c) || out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and out must not be NULL");
    auto i = c->client->info();
    if (!i.ok()) return set_error(i.error());
    *out = pmd_info{};
    copy(out->product, i->product());
    copy(out->daemon_version, i->daemon_version());
    copy(out->build_revision, i->build_revision());
    out->api_major = i->api_major();
    out->api_minor = i->api_minor();
    copy(out->tool_id, i->tool_id());
    copy(out->hostname, i->hostname());
    out->simulated = i->simulated() ? 1 : 0;
    copy(out->active_calibration_id, i->active_calibration_id());
    return set_ok();
  });
}

int pmd_daemon_version(pmd_client* c, char* buf, size_t capacity) {
  return guarded([&]() -> int {
    if (no_client(c) || buf == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and buf must not be NULL");
    auto i = c->client->info();
    if (!i.ok()) return set_error(i.error());
    const std::string& v = i->daemon_version();
    if (capacity < v.size() + 1)
      return set_error(PMD_E_BUFFER_TOO_SMALL, "needs " + std::to_string(v.size() + 1) + " bytes", "capacity");
    std::memcpy(buf, v.c_str(), v.size() + 1);
    return set_ok();
  });
}

int pmd_get_status(pmd_client* c, pmd_tool_status* out) {
  return guarded([&]() -> int {
    if (no_client(c) || out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and out must not be NULL");
    auto s = c->client->status();
    if (!s.ok()) return set_error(s.error());
    *out = pmd_tool_status{};
    out->state = s->state();
    copy(out->state_name, pmd::to_string(s->state()));
    out->current_measurement_id = s->current_measurement_id();
    out->progress_percent = s->progress_percent();
    copy(out->step, s->step());
    out->last_error_code = s->last_error().code();
    copy(out->last_error_name, s->last_error().name());
    copy(out->last_error_reason, s->last_error().reason());
    out->results_since_start = s->results_since_start();
    out->last_result_id = s->last_result_id();
    return set_ok();
  });
}

int pmd_start(pmd_client* c, const char* wafer_id, const char* lot, uint32_t slot, int kind, const char* recipe, int64_t* id_out) {
  return pmd_start_request(c, wafer_id, lot, slot, kind, recipe, 0, nullptr, id_out);
}

int pmd_start_request(pmd_client* c, const char* wafer_id, const char* lot, uint32_t slot, int kind, const char* recipe,
                      uint32_t recipe_version, const char* request_id, int64_t* id_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    if (kind < PMD_KIND_UNSPECIFIED || kind > PMD_KIND_POST)
      return set_error(PMD_E_INVALID_ARGUMENT, "must be PMD_KIND_UNSPECIFIED .. PMD_KIND_POST, got " + std::to_string(kind), "kind");
    pmd::StartOptions o;
    o.wafer_id = text(wafer_id, "wafer_id");
    o.lot = text(lot, "lot");
    o.slot = slot;
    o.kind = static_cast<pmd::v1::MeasurementKind>(kind);
    o.recipe = text(recipe, "recipe");
    if (recipe_version > 0) o.recipe_version = recipe_version;
    o.request_id = text(request_id, "request_id");
    auto m = c->client->start(o);
    if (!m.ok()) return set_error(m.error());
    if (id_out != nullptr) *id_out = m->id();
    return set_ok();
  });
}

int pmd_reprocess(pmd_client* c, int64_t id, const char* recipe, uint32_t recipe_version, int64_t* id_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto m = c->client->reprocess(id, text(recipe, "recipe"), recipe_version > 0 ? std::optional<std::uint32_t>(recipe_version) : std::nullopt);
    if (!m.ok()) return set_error(m.error());
    if (id_out != nullptr) *id_out = m->id();
    return set_ok();
  });
}

int pmd_wait(pmd_client* c, int64_t id, int32_t timeout_ms, pmd_measurement* out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    const auto timeout = timeout_ms > 0 ? std::chrono::milliseconds(timeout_ms) : std::chrono::milliseconds(600000);
    auto m = c->client->wait(id, timeout);
    if (!m.ok()) return set_error(m.error());
    return ended(*m, out);
  });
}

int pmd_get_measurement(pmd_client* c, int64_t id, pmd_measurement* out) {
  return guarded([&]() -> int {
    if (no_client(c) || out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and out must not be NULL");
    auto m = c->client->get(id);
    if (!m.ok()) return set_error(m.error());
    fill(*m, out);
    return set_ok();
  });
}

int pmd_abort(pmd_client* c, int64_t id) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto r = c->client->abort(id);
    if (!r.ok()) return set_error(r.error());
    return set_ok();
  });
}

int pmd_reset_error(pmd_client* c) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto r = c->client->reset_error();
    if (!r.ok()) return set_error(r.error());
    return set_ok();
  });
}

int pmd_map_grid_of(pmd_client* c, int64_t id, const char* name, pmd_map_grid* grid) {
  return guarded([&]() -> int {
    if (no_client(c) || grid == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and grid must not be NULL");
    pmd::v1::MapInfo m;
    if (int rc = find_map(c, id, text(name, "name"), &m); rc != PMD_OK) return rc;
    fill_grid(m, grid);
    return set_ok();
  });
}

int pmd_list_maps(pmd_client* c, int64_t id, pmd_map_info* out, size_t capacity, size_t* count_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto s = c->client->summary(id);
    if (!s.ok()) return set_error(s.error());
    return put_list(s->maps(), out, capacity, count_out,
                    "measurement " + std::to_string(id) + " has " + std::to_string(s->maps().size()) + " maps");
  });
}

int pmd_fetch_map(pmd_client* c, int64_t id, const char* name, float* values, size_t capacity, size_t* count_out,
                  pmd_map_grid* grid) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    const std::string map = text(name, "name");
    pmd::v1::MapInfo info;
    if (int rc = find_map(c, id, map, &info); rc != PMD_OK) return rc;
    const std::size_t n = std::size_t{info.grid().nx()} * info.grid().ny();
    if (count_out != nullptr) *count_out = n;
    fill_grid(info, grid);
    if (values == nullptr || capacity < n)
      return set_error(PMD_E_BUFFER_TOO_SMALL, "map \"" + map + "\" has " + std::to_string(n) + " values, the buffer holds " +
                                                   std::to_string(values == nullptr ? 0 : capacity), "capacity");
    auto m = c->client->fetch_map(id, map);
    if (!m.ok()) return set_error(m.error());
    if (m->values.size() > capacity) return set_error(PMD_E_BUFFER_TOO_SMALL, "the map changed size", "capacity");
    std::memcpy(values, m->values.data(), m->values.size() * sizeof(float));
    if (count_out != nullptr) *count_out = m->values.size();
    return set_ok();
  });
}

int pmd_fetch_map_tiff(pmd_client* c, int64_t id, const char* name, unsigned char* buf, size_t capacity, size_t* size_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    const std::string map = text(name, "name");
    pmd::v1::MapInfo info;
    if (int rc = find_map(c, id, map, &info); rc != PMD_OK) return rc;
    const std::size_t n = info.tiff_bytes();
    if (size_out != nullptr) *size_out = n;
    if (buf == nullptr || capacity < n)
      return set_error(PMD_E_BUFFER_TOO_SMALL, "map \"" + map + "\" is " + std::to_string(n) + " bytes", "capacity");
    auto b = c->client->fetch_map_bytes(id, map);
    if (!b.ok()) return set_error(b.error());
    if (b->size() > capacity) return set_error(PMD_E_BUFFER_TOO_SMALL, "the map changed size", "capacity");
    std::memcpy(buf, b->data(), b->size());
    if (size_out != nullptr) *size_out = b->size();
    return set_ok();
  });
}

int pmd_recipe_put(pmd_client* c, const char* json, uint32_t* version_out) {
  return guarded([&]() -> int {
    if (no_client(c) || json == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and json must not be NULL");
    auto r = c->client->put_recipe(text(json, "json"));
    if (!r.ok()) return set_error(r.error());
    if (version_out != nullptr) *version_out = r->version();
    return set_ok();
  });
}

int pmd_calibration_verify(pmd_client* c, const char* calibration_id, const pmd_sphere* sphere, int32_t timeout_ms,
                           pmd_verification* out) {
  return guarded([&]() -> int {
    if (no_client(c) || sphere == nullptr || out == nullptr)
      return set_error(PMD_E_INVALID_ARGUMENT, "client, sphere and out must not be NULL");
    pmd::v1::VerifyCalibrationRequest req;
    req.set_calibration_id(text(calibration_id, "calibration_id"));
    req.set_radius_mm(sphere->radius_mm);
    req.set_aperture_mm(sphere->aperture_mm);
    req.set_nominal_z_mm(sphere->nominal_z_mm);
    req.set_grid_mm(sphere->grid_mm);
    req.set_edge_exclusion_mm(sphere->edge_exclusion_mm);
    // 0: pmdd's default, as the struct's comment says (a tolerance of 0
    // could never pass, so nothing is lost).
    if (sphere->max_radius_error_pct != 0) req.set_max_radius_error_pct(sphere->max_radius_error_pct);
    if (sphere->max_pv_um != 0) req.set_max_pv_um(sphere->max_pv_um);
    if (sphere->max_rms_um != 0) req.set_max_rms_um(sphere->max_rms_um);
    const auto timeout = timeout_ms > 0 ? std::chrono::milliseconds(timeout_ms) : std::chrono::milliseconds(900000);
    auto r = c->client->verify_calibration(req, timeout);
    if (!r.ok()) return set_error(r.error());
    *out = pmd_verification{};
    out->passed = r->passed() ? 1 : 0;
    copy(out->calibration_id, r->calibration_id());
    out->measurement_id = r->measurement_id();
    out->nominal_radius_mm = r->nominal_radius_mm();
    out->measured_radius_mm = r->measured_radius_mm();
    out->radius_error_pct = r->radius_error_pct();
    out->residual_pv_um = r->residual_pv_um();
    out->residual_rms_um = r->residual_rms_um();
    out->nodes = r->nodes();
    copy(out->exceeded, joined(r->exceeded(), ","));
    out->time_unix_ms = r->time_unix_ms();
    return set_ok();
  });
}

int pmd_calibration_fit(pmd_client* c, const int64_t* view_ids, size_t count, const char* camera_json, const char* label,
                        uint32_t stride_px, int no_sag, int32_t timeout_ms, pmd_fit_result* out) {
  return guarded([&]() -> int {
    if (no_client(c) || out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and out must not be NULL");
    if (view_ids == nullptr && count > 0) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL with a count", "view_ids");
    pmd::v1::FitCalibrationRequest req;
    for (size_t k = 0; k < count; ++k) req.add_view_ids(view_ids[k]);
    req.set_camera_json(text(camera_json, "camera_json"));
    req.set_label(text(label, "label"));
    req.set_stride_px(stride_px);
    req.set_no_sag(no_sag != 0);
    const auto timeout = timeout_ms > 0 ? std::chrono::milliseconds(timeout_ms) : std::chrono::milliseconds(300000);
    auto r = c->client->fit_calibration(req, timeout);
    if (!r.ok()) return set_error(r.error());
    *out = pmd_fit_result{};
    copy(out->calibration_id, r->calibration().id());
    out->created = r->created() ? 1 : 0;
    out->views = static_cast<uint32_t>(r->views_size());
    for (int i = 0; i < 3; ++i) {
      if (i < r->screen_translation_mm_size()) out->screen_translation_mm[i] = r->screen_translation_mm(i);
      if (i < r->screen_translation_std_mm_size()) out->screen_translation_std_mm[i] = r->screen_translation_std_mm(i);
      if (i < r->screen_rotation_std_deg_size()) out->screen_rotation_std_deg[i] = r->screen_rotation_std_deg(i);
    }
    for (const auto& v : r->views()) out->worst_residual_rms_px = std::max(out->worst_residual_rms_px, v.residual_rms_px());
    out->sag_pv_mm = r->sag_pv_mm();
    out->seconds = r->seconds();
    return set_ok();
  });
}

int pmd_calibration_fit_camera(pmd_client* c, const int64_t* view_ids, size_t count, uint32_t cols, uint32_t rows, double square_mm,
                               int check_only, int32_t timeout_ms, pmd_camera_fit_result* out, char* camera_json, size_t capacity,
                               size_t* size_out) {
  return guarded([&]() -> int {
    if (no_client(c) || out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and out must not be NULL");
    if (view_ids == nullptr && count > 0) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL with a count", "view_ids");
    if (camera_json == nullptr && capacity > 0) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL with a capacity", "camera_json");
    pmd::v1::FitCalibrationRequest req;
    for (size_t k = 0; k < count; ++k) req.add_view_ids(view_ids[k]);
    req.set_kind(pmd::v1::FIT_KIND_CAMERA);
    req.set_board_cols(cols);
    req.set_board_rows(rows);
    req.set_board_square_mm(square_mm);
    req.set_check_only(check_only != 0);
    const auto timeout = timeout_ms > 0 ? std::chrono::milliseconds(timeout_ms) : std::chrono::milliseconds(300000);
    auto r = c->client->fit_calibration(req, timeout);
    if (!r.ok()) return set_error(r.error());
    *out = pmd_camera_fit_result{};
    out->views = static_cast<uint32_t>(r->views_size());
    out->worst_coverage = r->views_size() > 0 ? 1.0 : 0.0;
    for (const auto& v : r->views()) {
      if (v.corners() > 0) ++out->corners_found;
      out->worst_coverage = std::min(out->worst_coverage, v.coverage());
    }
    if (r->intrinsics_size() == 4 && r->intrinsics_std_size() == 4) {
      out->fx = r->intrinsics(0), out->fy = r->intrinsics(1), out->cx = r->intrinsics(2), out->cy = r->intrinsics(3);
      out->fx_std = r->intrinsics_std(0), out->fy_std = r->intrinsics_std(1), out->cx_std = r->intrinsics_std(2), out->cy_std = r->intrinsics_std(3);
    }
    out->rms_px = r->camera_rms_px();
    if (r->camera_json().empty() && capacity == 0) {
      if (size_out != nullptr) *size_out = 0;
      return set_ok();
    }
    return put_text(r->camera_json(), camera_json, capacity, size_out, "camera.json");
  });
}

int pmd_list_measurements(pmd_client* c, const pmd_measurement_filter* f, pmd_measurement* out, size_t capacity, size_t* count_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    if (count_out != nullptr) *count_out = 0;
    if (out == nullptr && capacity > 0) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL with a capacity", "out");
    if (capacity == 0) return set_ok();
    pmd::v1::MeasurementFilter filter;
    if (f != nullptr) {
      if (f->wafer_id != nullptr) filter.set_wafer_id(text(f->wafer_id, "filter.wafer_id"));
      if (f->lot != nullptr) filter.set_lot(text(f->lot, "filter.lot"));
      if (f->recipe_name != nullptr) filter.set_recipe_name(text(f->recipe_name, "filter.recipe_name"));
      if (f->state < 0 || f->state > PMD_MEAS_PURGED)
        return set_error(PMD_E_INVALID_ARGUMENT, "must be 0 or a PMD_MEAS_*, got " + std::to_string(f->state), "filter.state");
      if (f->kind < 0 || f->kind > PMD_KIND_POST)
        return set_error(PMD_E_INVALID_ARGUMENT, "must be 0 or a PMD_KIND_*, got " + std::to_string(f->kind), "filter.kind");
      filter.set_state(static_cast<pmd::v1::MeasurementState>(f->state));
      filter.set_kind(static_cast<pmd::v1::MeasurementKind>(f->kind));
      if (f->started_from_unix_ms != 0) filter.set_started_from_unix_ms(f->started_from_unix_ms);
      if (f->started_to_unix_ms != 0) filter.set_started_to_unix_ms(f->started_to_unix_ms);
    }
    auto list = c->client->list(filter, capacity);
    if (!list.ok()) return set_error(list.error());
    const std::size_t n = std::min(capacity, list->size());
    for (std::size_t i = 0; i < n; ++i) fill((*list)[i], &out[i]);
    if (count_out != nullptr) *count_out = n;
    return set_ok();
  });
}

int pmd_get_summary_json(pmd_client* c, int64_t id, char* buf, size_t capacity, size_t* size_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto s = c->client->summary(id);
    if (!s.ok()) return set_error(s.error());
    return put_text(s->summary_json(), buf, capacity, size_out, "the summary");
  });
}

int pmd_recipe_list(pmd_client* c, pmd_recipe_summary* out, size_t capacity, size_t* count_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto list = c->client->list_recipes();
    if (!list.ok()) return set_error(list.error());
    return put_list(*list, out, capacity, count_out, "there are " + std::to_string(list->size()) + " recipes");
  });
}

int pmd_recipe_get(pmd_client* c, const char* name, uint32_t version, char* buf, size_t capacity, size_t* size_out, uint32_t* version_out) {
  return guarded([&]() -> int {
    if (no_client(c) || name == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and name must not be NULL");
    auto r = c->client->get_recipe(text(name, "name"), version > 0 ? std::optional<std::uint32_t>(version) : std::nullopt);
    if (!r.ok()) return set_error(r.error());
    if (version_out != nullptr) *version_out = r->version();
    return put_text(r->json(), buf, capacity, size_out, "the recipe");
  });
}

int pmd_recipe_validate(pmd_client* c, const char* json, int* valid_out) {
  return guarded([&]() -> int {
    if (no_client(c) || json == nullptr || valid_out == nullptr)
      return set_error(PMD_E_INVALID_ARGUMENT, "client, json and valid_out must not be NULL");
    auto r = c->client->validate_recipe(text(json, "json"));
    if (!r.ok()) return set_error(r.error());
    *valid_out = r->valid() ? 1 : 0;
    if (r->valid()) return set_ok();
    // The check ran: PMD_OK, with the recipe's fault as the last error.
    const pmd::v1::ErrorDetail& d = r->error();
    set_error(PMD_E_INVALID_ARGUMENT, d.reason(), d.field());
    g_error.fault_code = d.code();
    copy(g_error.fault_name, d.name());
    copy(g_error.action, d.action());
    return PMD_OK;
  });
}

int pmd_recipe_delete(pmd_client* c, const char* name) {
  return guarded([&]() -> int {
    if (no_client(c) || name == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and name must not be NULL");
    auto r = c->client->remove_recipe(text(name, "name"));
    if (!r.ok()) return set_error(r.error());
    return set_ok();
  });
}

int pmd_calibration_list(pmd_client* c, pmd_calibration* out, size_t capacity, size_t* count_out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto list = c->client->list_calibrations();
    if (!list.ok()) return set_error(list.error());
    return put_list(*list, out, capacity, count_out, "there are " + std::to_string(list->size()) + " calibrations");
  });
}

int pmd_calibration_upload(pmd_client* c, const unsigned char* bytes, size_t size, const char* label, int activate, pmd_calibration* out) {
  return guarded([&]() -> int {
    if (no_client(c) || (bytes == nullptr && size > 0)) return set_error(PMD_E_INVALID_ARGUMENT, "client and bytes must not be NULL");
    auto r = c->client->upload_calibration(std::string(reinterpret_cast<const char*>(bytes), size), text(label, "label"), activate != 0);
    if (!r.ok()) return set_error(r.error());
    if (out != nullptr) fill(r->calibration(), out);
    return set_ok();
  });
}

int pmd_calibration_activate(pmd_client* c, const char* id, pmd_calibration* out) {
  return guarded([&]() -> int {
    if (no_client(c) || id == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and id must not be NULL");
    auto r = c->client->activate_calibration(text(id, "id"));
    if (!r.ok()) return set_error(r.error());
    if (out != nullptr) fill(*r, out);
    return set_ok();
  });
}

int pmd_watch(pmd_client* c, int64_t id, pmd_progress_fn on_progress, void* user, pmd_measurement* out) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto m = c->client->watch(id, [&](const pmd::v1::MeasurementProgress& p) {
      return on_progress == nullptr || on_progress(user, p.id(), p.progress_percent(), p.step().c_str()) == 0;
    });
    if (!m.ok()) return set_error(m.error());
    return ended(*m, out);
  });
}

int pmd_watch_events(pmd_client* c, pmd_event_fn on_event, void* user) { return pmd_watch_events_of(c, nullptr, 0, on_event, user); }

int pmd_watch_events_of(pmd_client* c, const int* types, size_t count, pmd_event_fn on_event, void* user) {
  return guarded([&]() -> int {
    if (no_client(c) || on_event == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and on_event must not be NULL");
    if (count > 0 && types == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL when count > 0", "types");
    std::vector<pmd::v1::EventType> wanted;
    for (size_t k = 0; k < count; ++k) wanted.push_back(static_cast<pmd::v1::EventType>(types[k]));  // pmdd judges the numbers
    pmd_event e;
    auto r = c->client->watch_events(
        [&](const pmd::v1::Event& ev) {
          fill(ev, &e);
          return on_event(user, &e) == 0;
        },
        wanted);
    if (!r.ok()) return set_error(r.error());
    return set_ok();
  });
}

int pmd_has_capability(pmd_client* c, const char* name, int* has_out) {
  return guarded([&]() -> int {
    if (no_client(c) || name == nullptr || has_out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client, name and has_out must not be NULL");
    const auto& caps = c->client->cached_info().capabilities();
    *has_out = std::find(caps.begin(), caps.end(), std::string(name)) != caps.end() ? 1 : 0;
    return set_ok();
  });
}

int pmd_get_limits(pmd_client* c, pmd_limits* out) {
  return guarded([&]() -> int {
    if (no_client(c) || out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and out must not be NULL");
    const pmd::v1::Limits& l = c->client->cached_info().limits();
    *out = pmd_limits{};
    out->max_message_bytes = l.max_message_bytes();
    out->max_chunk_bytes = l.max_chunk_bytes();
    out->default_chunk_bytes = l.default_chunk_bytes();
    out->max_page_size = l.max_page_size();
    out->default_page_size = l.default_page_size();
    out->max_recipe_bytes = l.max_recipe_bytes();
    out->max_config_bytes = l.max_config_bytes();
    out->max_calibration_bytes = l.max_calibration_bytes();
    out->max_wafer_id_length = l.max_wafer_id_length();
    out->max_lot_length = l.max_lot_length();
    out->max_slot = l.max_slot();
    out->event_queue_capacity = l.event_queue_capacity();
    return set_ok();
  });
}

int pmd_config_get(pmd_client* c, int effective, char* buf, size_t capacity, size_t* size_out, char* revision, size_t revision_capacity) {
  return guarded([&]() -> int {
    if (no_client(c)) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "client");
    auto r = c->client->get_config();
    if (!r.ok()) return set_error(r.error());
    put_short(r->revision(), revision, revision_capacity);
    return put_text(effective != 0 ? r->effective_json() : r->json(), buf, capacity, size_out, "the config");
  });
}

int pmd_config_set(pmd_client* c, const char* json, const char* expected_revision, int validate_only, char* applied,
                   size_t applied_capacity, char* restart_required, size_t restart_capacity, char* revision, size_t revision_capacity) {
  return guarded([&]() -> int {
    if (no_client(c) || json == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client and json must not be NULL");
    auto r = c->client->set_config(text(json, "json"), text(expected_revision, "expected_revision"), validate_only != 0);
    if (!r.ok()) return set_error(r.error());
    put_short(joined(r->applied(), ","), applied, applied_capacity);
    put_short(joined(r->restart_required(), ","), restart_required, restart_capacity);
    put_short(r->revision(), revision, revision_capacity);
    return set_ok();
  });
}

int pmd_transfer_new(int encoding, uint32_t chunk_bytes, pmd_transfer** out) {
  return guarded([&]() -> int {
    if (out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "out");
    *out = nullptr;
    if (encoding != PMD_ENCODING_TIFF && encoding != PMD_ENCODING_RAW_F32LE)
      return set_error(PMD_E_INVALID_ARGUMENT, "must be PMD_ENCODING_TIFF or PMD_ENCODING_RAW_F32LE, got " + std::to_string(encoding), "encoding");
    *out = new pmd_transfer{static_cast<pmd::v1::MapEncoding>(encoding), chunk_bytes, {}, 0, {}};
    return set_ok();
  });
}

void pmd_transfer_free(pmd_transfer* t) { delete t; }

int pmd_fetch_map_resume(pmd_client* c, int64_t id, const char* name, pmd_transfer* t, pmd_chunk_fn on_chunk, void* user) {
  return guarded([&]() -> int {
    if (no_client(c) || t == nullptr || name == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "client, name and transfer must not be NULL");
    const std::string map = text(name, "name");
    if (t->transfer.started && (t->id != id || t->name != map))
      return set_error(PMD_E_INVALID_ARGUMENT, "is of map \"" + t->name + "\" of measurement " + std::to_string(t->id) + ": use a new one",
                       "transfer");
    t->id = id;
    t->name = map;
    pmd::FetchOptions o;
    o.encoding = t->encoding;
    o.chunk_bytes = t->chunk_bytes;
    if (on_chunk != nullptr) o.on_chunk = [&](std::uint64_t held, std::uint64_t total) { return on_chunk(user, held, total) == 0; };
    auto r = c->client->fetch_map_into(id, map, t->transfer, o);
    if (!r.ok()) return set_error(r.error());
    return set_ok();
  });
}

int pmd_transfer_state(const pmd_transfer* t, uint64_t* held, uint64_t* total, int* complete) {
  if (t == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "transfer");
  if (held != nullptr) *held = t->transfer.data.size();
  if (total != nullptr) *total = t->transfer.total_size;
  if (complete != nullptr) *complete = t->transfer.complete ? 1 : 0;
  return set_ok();
}

int pmd_transfer_copy(const pmd_transfer* t, unsigned char* buf, size_t capacity, size_t* size_out) {
  return guarded([&]() -> int {
    if (t == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "transfer");
    const std::string& d = t->transfer.data;
    if (size_out != nullptr) *size_out = d.size();
    if (d.empty()) return set_ok();
    if (buf == nullptr || capacity < d.size())
      return set_error(PMD_E_BUFFER_TOO_SMALL, "the transfer holds " + std::to_string(d.size()) + " bytes", "capacity");
    std::memcpy(buf, d.data(), d.size());
    return set_ok();
  });
}

int pmd_frames_transfer_new(uint32_t chunk_bytes, pmd_frames_transfer** out) {
  return guarded([&]() -> int {
    if (out == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "out");
    *out = new pmd_frames_transfer{chunk_bytes, {}, 0, false};
    return set_ok();
  });
}

void pmd_frames_transfer_free(pmd_frames_transfer* t) { delete t; }

int pmd_fetch_frames(pmd_client* c, int64_t id, pmd_frames_transfer* t, pmd_frame_fn on_frame, void* user) {
  return guarded([&]() -> int {
    if (no_client(c) || t == nullptr || on_frame == nullptr)
      return set_error(PMD_E_INVALID_ARGUMENT, "client, transfer and on_frame must not be NULL");
    if (t->started && t->id != id)
      return set_error(PMD_E_INVALID_ARGUMENT, "is of the frames of measurement " + std::to_string(t->id) + ": use a new one", "transfer");
    t->id = id;
    t->started = true;
    auto r = c->client->fetch_frames(
        id, t->transfer,
        [&](const pmd::Frame& f) {
          return on_frame(user, f.index, f.frame_count, f.name.c_str(), reinterpret_cast<const unsigned char*>(f.data.data()),
                          f.data.size()) == 0;
        },
        t->chunk_bytes);
    if (!r.ok()) return set_error(r.error());
    return set_ok();
  });
}

int pmd_frames_transfer_state(const pmd_frames_transfer* t, uint32_t* next_index, uint32_t* count, int* complete) {
  if (t == nullptr) return set_error(PMD_E_INVALID_ARGUMENT, "must not be NULL", "transfer");
  if (next_index != nullptr) *next_index = t->transfer.next_index;
  if (count != nullptr) *count = t->transfer.frame_count;
  if (complete != nullptr) *complete = t->transfer.complete ? 1 : 0;
  return set_ok();
}

}  // extern "C"
