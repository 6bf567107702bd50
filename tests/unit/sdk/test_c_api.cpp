// The C API (pmd.h) against a live pmdd: connect, info, status, start,
// wait, the map's size asked first and then the map fetched into the
// caller's buffer (equal to the C++ client's values), a TIFF into a buffer,
// a recipe put, a calibration verification, and the numbered errors with
// the thread's last error.
// The C library only (no pmd::Client in this process): values are checked
// against the result directory's files.
#include <cmath>
#include <cstring>
#include <fstream>
// GCC 12's libstdc++ <regex>, inlined at -O1 under -fsanitize=address
// (the asan preset), trips -Wmaybe-uninitialized inside std::function's
// move (GCC bug 105616): a false positive in the library, not in this
// file. Off for the whole file: the warning is reported where the library
// code is inlined, after the include.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <regex>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "calibration_sample.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/images.hpp"
#include "live_pmdd.hpp"
#include "pmd/pmd.h"

namespace {

using pmd::test::LivePmdd;

bool answers(const std::string& target) {
  pmd_client* c = nullptr;
  if (pmd_connect(target.c_str(), nullptr, nullptr, nullptr, &c) != PMD_OK) return false;
  pmd_close(c);
  return true;
}

std::string read_bytes(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

TEST(SdkCApi, ConnectStartWaitAndFetchAMapIntoABuffer) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  EXPECT_STREQ(pmd_version(), PMD_SDK_VERSION);

  pmd_client* c = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "engineer", &c), PMD_OK) << pmd_last_error_message();
  ASSERT_NE(c, nullptr);
  pmd_info info;
  ASSERT_EQ(pmd_get_info(c, &info), PMD_OK);
  EXPECT_STREQ(info.product, "pmdd");
  EXPECT_EQ(info.api_major, 1u);
  EXPECT_EQ(info.simulated, 1);
  char version[64];
  ASSERT_EQ(pmd_daemon_version(c, version, sizeof version), PMD_OK);
  EXPECT_STREQ(version, info.daemon_version);
  char tiny[1];
  EXPECT_EQ(pmd_daemon_version(c, tiny, sizeof tiny), PMD_E_BUFFER_TOO_SMALL);

  pmd_tool_status st;
  ASSERT_EQ(pmd_get_status(c, &st), PMD_OK);
  EXPECT_TRUE(st.state == PMD_STATE_IDLE || st.state == PMD_STATE_READY) << st.state_name;

  uint32_t version_stored = 0;
  ASSERT_EQ(pmd_recipe_put(c,
                           R"({"name": "c-api-300", "substrate": {"material": "si100", "thickness_um": 775},)"
                           R"( "film": {"thickness_nm": 500}})",
                           &version_stored),
            PMD_OK)
      << pmd_last_error_message();
  EXPECT_EQ(version_stored, 1u);
  EXPECT_EQ(pmd_recipe_put(c, R"({"name": "c-api-bad", "substrate": {"material": "si100", "thickness_um": 775}, "film": {"thickness_nm": 500}, "grid_mm": 0})", nullptr), PMD_E_INVALID_ARGUMENT);
  pmd_error e;
  ASSERT_EQ(pmd_last_error(&e), PMD_OK);
  EXPECT_EQ(e.code, PMD_E_INVALID_ARGUMENT);
  EXPECT_EQ(e.grpc_code, 3);
  EXPECT_EQ(e.fault_code, 401u);
  EXPECT_STREQ(e.fault_name, "recipe_invalid");
  EXPECT_NE(std::strstr(e.field, "grid_mm"), nullptr) << e.field;
  EXPECT_GT(std::strlen(e.action), 0u);

  // A start refused names the field; then one that runs.
  int64_t id = 0;
  EXPECT_EQ(pmd_start(c, "", nullptr, 0, PMD_KIND_SINGLE, nullptr, &id), PMD_E_INVALID_ARGUMENT);
  ASSERT_EQ(pmd_last_error(&e), PMD_OK);
  EXPECT_EQ(e.fault_code, 403u);
  EXPECT_STREQ(e.field, "wafer_id");
  EXPECT_EQ(pmd_start(c, "W1", nullptr, 0, 7, nullptr, &id), PMD_E_INVALID_ARGUMENT);
  ASSERT_EQ(pmd_start(c, "sim-300-200", "LOT-C", 4, PMD_KIND_SINGLE, nullptr, &id), PMD_OK) << pmd_last_error_message();
  ASSERT_GT(id, 0);
  pmd_measurement m;
  ASSERT_EQ(pmd_wait(c, id, 300000, &m), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(m.id, id);
  EXPECT_EQ(m.state, PMD_MEAS_DONE);
  EXPECT_STREQ(m.state_name, "done");
  EXPECT_STREQ(m.wafer_id, "sim-300-200");
  EXPECT_STREQ(m.lot, "LOT-C");
  EXPECT_EQ(m.slot, 4u);
  EXPECT_EQ(m.kind, PMD_KIND_SINGLE);
  EXPECT_EQ(m.has_shape, 1);
  EXPECT_TRUE(std::isfinite(m.bow_um));
  EXPECT_EQ(m.has_stress, 0);
  EXPECT_TRUE(std::isnan(m.stress_mean_mpa));
  pmd_measurement again;
  ASSERT_EQ(pmd_get_measurement(c, id, &again), PMD_OK);
  EXPECT_EQ(again.bow_um, m.bow_um);

  // Size first, then into a buffer of that size.
  size_t count = 0;
  pmd_map_grid grid;
  ASSERT_EQ(pmd_fetch_map(c, id, "height", nullptr, 0, &count, &grid), PMD_E_BUFFER_TOO_SMALL);
  ASSERT_EQ(count, std::size_t{grid.nx} * grid.ny);
  ASSERT_GT(count, 0u);
  EXPECT_STREQ(grid.unit, "um");
  pmd_map_grid grid2;
  ASSERT_EQ(pmd_map_grid_of(c, id, "height", &grid2), PMD_OK);
  EXPECT_EQ(grid2.nx, grid.nx);
  std::vector<float> values(count);
  EXPECT_EQ(pmd_fetch_map(c, id, "height", values.data(), count - 1, &count, &grid), PMD_E_BUFFER_TOO_SMALL);
  ASSERT_EQ(pmd_fetch_map(c, id, "height", values.data(), values.size(), &count, &grid), PMD_OK) << pmd_last_error_message();
  std::size_t valid = 0;
  for (float v : values) valid += std::isfinite(v) ? 1 : 0;
  EXPECT_GT(valid, count / 2);

  const auto dir = pmdd.state_dir() / "results" / std::to_string(id);
  auto stored = pmd::read_map_tiff(dir / "height.tif", pmd::Grid{grid.x0_mm, grid.y0_mm, grid.dx_mm, grid.dy_mm,
                                                                  static_cast<int>(grid.nx), static_cast<int>(grid.ny)});
  ASSERT_TRUE(stored.ok()) << stored.error().message();
  ASSERT_EQ(stored->v.size(), values.size());
  std::size_t differ = 0;
  for (std::size_t k = 0; k < values.size(); ++k) {
    const float a = static_cast<float>(stored->v[k]);
    if (std::isnan(a) ? !std::isnan(values[k]) : std::memcmp(&a, &values[k], 4) != 0) ++differ;
  }
  EXPECT_EQ(differ, 0u);

  size_t tiff_size = 0;
  ASSERT_EQ(pmd_fetch_map_tiff(c, id, "height", nullptr, 0, &tiff_size), PMD_E_BUFFER_TOO_SMALL);
  std::vector<unsigned char> tiff(tiff_size);
  ASSERT_EQ(pmd_fetch_map_tiff(c, id, "height", tiff.data(), tiff.size(), &tiff_size), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(std::string(tiff.begin(), tiff.end()), read_bytes(dir / "height.tif"));

  EXPECT_EQ(pmd_fetch_map(c, id, "no_such_map", values.data(), values.size(), &count, &grid), PMD_E_NOT_FOUND);
  EXPECT_NE(std::strstr(pmd_last_error_message(), "no_such_map"), nullptr) << pmd_last_error_message();
  EXPECT_EQ(pmd_get_measurement(c, 424242, &m), PMD_E_NOT_FOUND);
  ASSERT_EQ(pmd_last_error(&e), PMD_OK);
  EXPECT_EQ(e.fault_code, 407u);
  EXPECT_EQ(pmd_abort(c, 0), PMD_OK);
  EXPECT_EQ(pmd_reset_error(c), PMD_OK);

  // A verification on the simulator's own geometry: the calibration targets of docs/calibration.md
  // (0.1 %, 0.48 um PV, 0.045 um RMS) are pmdd's defaults and must hold;
  // a tolerance no measurement meets is an answer with its name; a bad
  // sphere is refused with fault 410 naming the field.
  pmd_sphere sphere{};
  sphere.radius_mm = 500;
  sphere.aperture_mm = 150;
  pmd_verification v{};
  ASSERT_EQ(pmd_calibration_verify(c, nullptr, &sphere, 0, &v), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(v.passed, 1) << v.exceeded;
  EXPECT_STREQ(v.calibration_id, "sim-truth");
  EXPECT_LE(std::abs(v.radius_error_pct), 0.1);
  EXPECT_LE(v.residual_pv_um, 0.48);
  EXPECT_LE(v.residual_rms_um, 0.045);
  EXPECT_STREQ(v.exceeded, "");
  EXPECT_GT(v.measurement_id, id);
  ASSERT_EQ(pmd_get_measurement(c, v.measurement_id, &m), PMD_OK);
  EXPECT_STREQ(m.wafer_id, "reference-sphere");
  EXPECT_EQ(m.judgement, 2);
  sphere.max_pv_um = 1e-6;
  ASSERT_EQ(pmd_calibration_verify(c, "", &sphere, 0, &v), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(v.passed, 0);
  EXPECT_STREQ(v.exceeded, "max_pv_um");
  sphere.max_pv_um = 0;
  sphere.aperture_mm = 5000;
  EXPECT_EQ(pmd_calibration_verify(c, nullptr, &sphere, 0, &v), PMD_E_INVALID_ARGUMENT);
  ASSERT_EQ(pmd_last_error(&e), PMD_OK);
  EXPECT_EQ(e.fault_code, 410u);
  EXPECT_STREQ(e.field, "aperture_mm");
  EXPECT_EQ(pmd_calibration_verify(c, nullptr, nullptr, 0, &v), PMD_E_INVALID_ARGUMENT);

  pmd_close(c);
  pmd_close(nullptr);

  // Tokens: a wrong one, and a role below the call's.
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), "wrong-token-wrong-token", nullptr, nullptr, &c), PMD_OK);
  EXPECT_EQ(pmd_get_status(c, &st), PMD_E_UNAUTHENTICATED);
  pmd_close(c);
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "viewer", &c), PMD_OK);
  EXPECT_EQ(pmd_start(c, "sim-300-200", nullptr, 0, PMD_KIND_SINGLE, nullptr, &id), PMD_E_PERMISSION);
  pmd_close(c);

  EXPECT_EQ(pmd_connect(nullptr, nullptr, nullptr, nullptr, nullptr), PMD_E_INVALID_ARGUMENT);
  EXPECT_EQ(pmd_get_status(nullptr, &st), PMD_E_INVALID_ARGUMENT);
  ASSERT_TRUE(pmdd.stop());
  c = reinterpret_cast<pmd_client*>(1);
  EXPECT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, nullptr, &c), PMD_E_CONNECT);
  EXPECT_EQ(c, nullptr);
  EXPECT_NE(std::strstr(pmd_last_error_message(), "cannot connect"), nullptr) << pmd_last_error_message();
  EXPECT_STREQ(pmd_strerror(PMD_E_CONNECT), "cannot connect to pmdd");
}

// pmd_connect_tls to a pmdd with TLS on 127.0.0.1 (docs/api.md "TLS"):
// pinned to the tool's certificate file it talks; without the pin it
// cannot connect; a malformed fingerprint is refused by name.
struct Progress {
  int calls = 0;
  double last = -1;
  bool increasing = true;
};

int count_progress(void* user, int64_t, double percent, const char*) {
  auto* p = static_cast<Progress*>(user);
  ++p->calls;
  p->increasing = p->increasing && percent >= p->last;
  p->last = percent;
  return 0;
}

int stop_at_first(void* user, int64_t, double, const char*) {
  ++static_cast<Progress*>(user)->calls;
  return 1;
}

struct Events {
  int seen = 0;
  int64_t result_of = 0;
};

int until_a_result(void* user, const pmd_event* e) {
  auto* ev = static_cast<Events*>(user);
  ++ev->seen;
  if (e->type != PMD_EVENT_RESULT) return 0;
  ev->result_of = e->measurement_id;
  return 1;
}

// The C API past one measurement: a start with a request id (sent twice:
// one measurement), progress through a callback and a callback that stops
// following, the event stream until a result, listing by wafer id and
// state with a page size, the summary's JSON, recipes listed, read,
// validated and deleted, calibrations uploaded, listed and activated,
// each bad argument with its code.
TEST(SdkCApi, ListsQueriesRecipesCalibrationsAndFollowsThroughCallbacks) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  pmd_client* c = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "admin", &c), PMD_OK) << pmd_last_error_message();

  int64_t id = 0, again = 0;
  ASSERT_EQ(pmd_start_request(c, "sim-300-80", "LOT-L", 1, PMD_KIND_SINGLE, nullptr, 0, "req-c-1", &id), PMD_OK) << pmd_last_error_message();
  Progress p;
  pmd_measurement m;
  ASSERT_EQ(pmd_watch(c, id, count_progress, &p, &m), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(m.state, PMD_MEAS_DONE);
  EXPECT_GT(p.calls, 1);
  EXPECT_TRUE(p.increasing);
  EXPECT_EQ(p.last, 100.0);
  ASSERT_EQ(pmd_start_request(c, "sim-300-80", "LOT-L", 1, PMD_KIND_SINGLE, nullptr, 0, "req-c-1", &again), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(again, id) << "the same request id: the same measurement, not a second";

  // A second one, followed through the event stream (another client, on a
  // thread of its own, subscribed before the start) to its result, and
  // through a progress callback that stops at once.
  pmd_client* events_client = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "viewer", &events_client), PMD_OK) << pmd_last_error_message();
  Events ev;
  int events_rc = -1;
  std::thread events([&] { events_rc = pmd_watch_events(events_client, until_a_result, &ev); });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // subscribed; the measurement takes seconds
  int64_t id2 = 0;
  ASSERT_EQ(pmd_start(c, "sim-300-80", "LOT-L", 2, PMD_KIND_SINGLE, nullptr, &id2), PMD_OK) << pmd_last_error_message();
  Progress stopped;
  EXPECT_EQ(pmd_watch(c, id2, stop_at_first, &stopped, nullptr), PMD_E_CANCELLED);
  EXPECT_EQ(stopped.calls, 1);
  events.join();
  EXPECT_EQ(events_rc, PMD_OK);
  EXPECT_EQ(ev.result_of, id2);
  EXPECT_GT(ev.seen, 1) << "state and progress events came before the result";
  pmd_close(events_client);
  ASSERT_EQ(pmd_wait(c, id2, 300000, nullptr), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(pmd_watch_events(c, nullptr, nullptr), PMD_E_INVALID_ARGUMENT);

  // Listing: newest first, at most the capacity, filtered.
  pmd_measurement list[4];
  size_t n = 0;
  ASSERT_EQ(pmd_list_measurements(c, nullptr, list, 4, &n), PMD_OK) << pmd_last_error_message();
  ASSERT_EQ(n, 2u);
  EXPECT_EQ(list[0].id, id2);
  EXPECT_EQ(list[1].id, id);
  ASSERT_EQ(pmd_list_measurements(c, nullptr, list, 1, &n), PMD_OK);
  EXPECT_EQ(n, 1u);
  EXPECT_EQ(list[0].id, id2);
  pmd_measurement_filter f{};
  f.wafer_id = "sim-300-80";
  f.state = PMD_MEAS_DONE;
  ASSERT_EQ(pmd_list_measurements(c, &f, list, 4, &n), PMD_OK);
  EXPECT_EQ(n, 2u);
  f.wafer_id = "no-such-wafer";
  ASSERT_EQ(pmd_list_measurements(c, &f, list, 4, &n), PMD_OK);
  EXPECT_EQ(n, 0u);
  f = pmd_measurement_filter{};
  f.started_to_unix_ms = list[0].started_unix_ms;  // paging back: older than the newest
  ASSERT_EQ(pmd_list_measurements(c, nullptr, list, 4, &n), PMD_OK);
  f.started_to_unix_ms = list[0].started_unix_ms;
  ASSERT_EQ(pmd_list_measurements(c, &f, list, 4, &n), PMD_OK);
  ASSERT_EQ(n, 1u);
  EXPECT_EQ(list[0].id, id);
  f = pmd_measurement_filter{};
  f.state = 9;
  EXPECT_EQ(pmd_list_measurements(c, &f, list, 4, &n), PMD_E_INVALID_ARGUMENT);
  EXPECT_EQ(pmd_list_measurements(c, nullptr, nullptr, 4, &n), PMD_E_INVALID_ARGUMENT);

  // The summary's JSON: the stored summary.json, byte for byte.
  size_t size = 0;
  EXPECT_EQ(pmd_get_summary_json(c, id, nullptr, 0, &size), PMD_E_BUFFER_TOO_SMALL);
  std::vector<char> text(size + 1);
  ASSERT_EQ(pmd_get_summary_json(c, id, text.data(), text.size(), &size), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(std::string(text.data()), read_bytes(pmdd.state_dir() / "results" / std::to_string(id) / "summary.json"));
  EXPECT_EQ(pmd_get_summary_json(c, 999999, text.data(), text.size(), &size), PMD_E_NOT_FOUND);

  // Recipes.
  const char* recipe = R"({"name": "c-list", "substrate": {"material": "si100", "thickness_um": 775}, "film": {"thickness_nm": 500}})";
  int valid = -1;
  ASSERT_EQ(pmd_recipe_validate(c, recipe, &valid), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(valid, 1);
  ASSERT_EQ(pmd_recipe_validate(c, R"({"name": "c-list", "grid_mm": 0})", &valid), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(valid, 0);
  pmd_error e;
  pmd_last_error(&e);
  EXPECT_EQ(e.fault_code, 401u) << e.message;
  EXPECT_NE(std::string(e.field).find("recipe"), std::string::npos) << e.message;
  uint32_t version = 0;
  ASSERT_EQ(pmd_recipe_put(c, recipe, &version), PMD_OK) << pmd_last_error_message();
  pmd_recipe_summary recipes[16];
  size_t count = 0;
  ASSERT_EQ(pmd_recipe_list(c, recipes, 16, &count), PMD_OK) << pmd_last_error_message();
  bool listed = false;
  for (size_t i = 0; i < count; ++i) listed = listed || (std::string(recipes[i].name) == "c-list" && recipes[i].version == version);
  EXPECT_TRUE(listed);
  EXPECT_EQ(pmd_recipe_list(c, recipes, 1, &count), count > 1 ? PMD_E_BUFFER_TOO_SMALL : PMD_OK);
  char json[8192];
  uint32_t got_version = 0;
  ASSERT_EQ(pmd_recipe_get(c, "c-list", 0, json, sizeof json, &size, &got_version), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(got_version, version);
  EXPECT_NE(std::string(json).find("\"c-list\""), std::string::npos) << json;
  char small[4];
  EXPECT_EQ(pmd_recipe_get(c, "c-list", 0, small, sizeof small, &size, nullptr), PMD_E_BUFFER_TOO_SMALL);
  EXPECT_EQ(size, std::strlen(json));
  ASSERT_EQ(pmd_recipe_delete(c, "c-list"), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(pmd_start(c, "sim-300-80", nullptr, 0, PMD_KIND_SINGLE, "c-list", &id2), PMD_E_NOT_FOUND);
  EXPECT_EQ(pmd_recipe_delete(c, "no-such-recipe"), PMD_E_NOT_FOUND);

  // Calibrations: one for the simulated camera and panel uploaded, listed,
  // activated; one for another camera refused by its field.
  pmd::CalibrationFile cal = pmd::test::sample_calibration_made_now();
  cal.camera.width = 1920;
  cal.camera.height = 1200;
  cal.screen.width_px = 3840;
  cal.screen.height_px = 2160;
  const std::string bytes = pmd::calibration_to_json(cal).dump(2);
  pmd_calibration uploaded;
  ASSERT_EQ(pmd_calibration_upload(c, reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), "c-api", 0, &uploaded), PMD_OK)
      << pmd_last_error_message();
  EXPECT_EQ(uploaded.active, 0);
  EXPECT_STREQ(uploaded.label, "c-api");
  EXPECT_EQ(uploaded.bytes, bytes.size());
  pmd_calibration cals[8];
  ASSERT_EQ(pmd_calibration_list(c, cals, 8, &count), PMD_OK) << pmd_last_error_message();
  bool found = false;
  for (size_t i = 0; i < count; ++i) found = found || std::string(cals[i].id) == uploaded.id;
  EXPECT_TRUE(found);
  pmd_calibration active;
  ASSERT_EQ(pmd_calibration_activate(c, uploaded.id, &active), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(active.active, 1);
  pmd_info info;
  ASSERT_EQ(pmd_get_info(c, &info), PMD_OK);
  EXPECT_STREQ(info.active_calibration_id, uploaded.id);
  cal.camera.width = 640;
  const std::string foreign = pmd::calibration_to_json(cal).dump(2);
  EXPECT_NE(pmd_calibration_upload(c, reinterpret_cast<const unsigned char*>(foreign.data()), foreign.size(), "foreign", 0, nullptr), PMD_OK);
  pmd_last_error(&e);
  EXPECT_EQ(e.fault_code, 305u) << e.message;
  EXPECT_EQ(pmd_calibration_activate(c, "no-such-id", nullptr), PMD_E_NOT_FOUND) << pmd_last_error_message();
  pmd_close(c);
}

// What the daemon serves, and its config file through the C API: a
// capability asked, the limits, the config read with its revision, a bad
// config refused by its JSON path, a stale revision refused, a good one
// stored with the keys that need a restart named.
TEST(SdkCApi, CapabilitiesLimitsAndTheConfig) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  pmd_client* c = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "admin", &c), PMD_OK) << pmd_last_error_message();
  int has = -1;
  ASSERT_EQ(pmd_has_capability(c, "measurements.fetch_map", &has), PMD_OK);
  EXPECT_EQ(has, 1);
  ASSERT_EQ(pmd_has_capability(c, "no.such.capability", &has), PMD_OK);
  EXPECT_EQ(has, 0);
  EXPECT_EQ(pmd_has_capability(c, nullptr, &has), PMD_E_INVALID_ARGUMENT);
  pmd_limits limits;
  ASSERT_EQ(pmd_get_limits(c, &limits), PMD_OK);
  EXPECT_EQ(limits.default_chunk_bytes, 1u << 20);
  EXPECT_EQ(limits.max_chunk_bytes, 2u << 20);
  EXPECT_EQ(limits.max_wafer_id_length, 32u);

  char json[65536];
  char revision[80] = "";
  size_t size = 0;
  ASSERT_EQ(pmd_config_get(c, 1, json, sizeof json, &size, revision, sizeof revision), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(size, std::strlen(json));
  EXPECT_NE(std::string(json).find("\"api\""), std::string::npos) << json;
  EXPECT_STRNE(revision, "");
  EXPECT_EQ(pmd_config_get(c, 0, nullptr, 0, &size, nullptr, 0), PMD_E_BUFFER_TOO_SMALL);

  char applied[512] = "", restart[512] = "";
  char next[80] = "";
  EXPECT_EQ(pmd_config_set(c, R"({"capture": {"retries": -1}})", nullptr, 1, applied, sizeof applied, restart, sizeof restart, next, sizeof next),
            PMD_E_INVALID_ARGUMENT);
  pmd_error e;
  pmd_last_error(&e);
  EXPECT_NE(std::string(e.field).find("capture.retries"), std::string::npos) << e.message;
  const char* good = R"({"plc": false, "api": {"tcp": ""}, "store": {"quota_mb": 100}})";
  EXPECT_NE(pmd_config_set(c, good, "not-the-revision", 0, applied, sizeof applied, restart, sizeof restart, next, sizeof next), PMD_OK);
  ASSERT_EQ(pmd_config_set(c, good, revision, 0, applied, sizeof applied, restart, sizeof restart, next, sizeof next), PMD_OK)
      << pmd_last_error_message();
  EXPECT_STRNE(next, revision);
  EXPECT_STREQ(applied, "store") << "the quota is in effect at once";
  EXPECT_STREQ(restart, "");
  ASSERT_EQ(pmd_config_set(c, R"({"plc": false, "api": {"tcp": ""}, "store": {"quota_mb": 100}, "processing": {"threads": 1}})", next, 0,
                           applied, sizeof applied, restart, sizeof restart, next, sizeof next), PMD_OK)
      << pmd_last_error_message();
  EXPECT_STREQ(applied, "");
  EXPECT_STREQ(restart, "processing");
  char stored[65536];
  char now[80] = "";
  ASSERT_EQ(pmd_config_get(c, 0, stored, sizeof stored, &size, now, sizeof now), PMD_OK);
  EXPECT_STREQ(now, next);
  EXPECT_NE(std::string(stored).find("100"), std::string::npos) << stored;
  pmd_close(c);
}

TEST(SdkCApi, ConnectTlsPinnedToTheToolsCertificate) {
  pmd::test::LiveOptions options;
  options.config = R"({"plc": false, "api": {"tcp": "127.0.0.1:0", "tls": true}})";
  LivePmdd pmdd(answers, options);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  std::smatch m;
  const std::string log = pmdd.log();
  ASSERT_TRUE(std::regex_search(log, m, std::regex(R"(API on 127\.0\.0\.1:0 \(port (\d+), TLS\))"))) << log;
  const std::string target = "127.0.0.1:" + m[1].str();
  const std::string cert = (pmdd.state_dir() / "tls" / "cert.pem").string();
  const std::string tokens = (pmdd.state_dir() / "tokens").string();

  pmd_client* c = nullptr;
  ASSERT_EQ(pmd_connect_tls(target.c_str(), nullptr, tokens.c_str(), "viewer", cert.c_str(), nullptr, nullptr, &c), PMD_OK)
      << pmd_last_error_message();
  pmd_tool_status st;
  EXPECT_EQ(pmd_get_status(c, &st), PMD_OK) << pmd_last_error_message();
  pmd_close(c);

  c = nullptr;
  EXPECT_EQ(pmd_connect(target.c_str(), nullptr, tokens.c_str(), "viewer", &c), PMD_E_CONNECT);
  EXPECT_EQ(c, nullptr);
  EXPECT_EQ(pmd_connect_tls(target.c_str(), nullptr, tokens.c_str(), "viewer", nullptr, "SHA256:12", nullptr, &c),
            PMD_E_INVALID_ARGUMENT);
  pmd_error e;
  ASSERT_EQ(pmd_last_error(&e), PMD_OK);
  EXPECT_STREQ(e.field, "tls_fingerprint") << e.message;
}

// Raw frames through the C API: a recipe that keeps them, its frames
// fetched by a callback that stops after two (PMD_E_CANCELLED, the
// transfer at frame 2) and resumed to the end, each equal to the stored
// PNG bit for bit; the event stream of one type only. Bad input: a NULL
// callback, a transfer of another measurement, a measurement that kept no
// frames (409), an event type pmdd does not know.
struct Frames {
  std::vector<std::string> names, data;
  uint32_t count = 0;
  size_t stop_after = 0;  // 0: never
};

int keep_frame(void* user, uint32_t index, uint32_t count, const char* name, const unsigned char* data, size_t size) {
  auto* f = static_cast<Frames*>(user);
  EXPECT_EQ(index, f->data.size()) << "frames in order, none twice";
  f->count = count;
  f->names.emplace_back(name);
  f->data.emplace_back(reinterpret_cast<const char*>(data), size);
  return f->stop_after != 0 && f->data.size() == f->stop_after ? 1 : 0;
}

struct TypedEvents {
  std::vector<int> types;
  int64_t result_of = 0;
};

pmd_error last_error() {
  pmd_error e{};
  pmd_last_error(&e);
  return e;
}

// Every stream begins with the current state (SPEC.md "WatchEvents"),
// whatever its types; then only those asked for.
int until_a_result_of_one_type(void* user, const pmd_event* e) {
  auto* ev = static_cast<TypedEvents*>(user);
  ev->types.push_back(e->type);
  if (e->type != PMD_EVENT_RESULT) return ev->types.size() > 1 ? 1 : 0;
  ev->result_of = e->measurement_id;
  return 1;
}

TEST(SdkCApi, RawFramesFetchedStoppedAndResumedAndEventsOfOneType) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  pmd_client* c = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "engineer", &c), PMD_OK) << pmd_last_error_message();
  std::vector<char> text(1 << 16);
  size_t size = 0;
  ASSERT_EQ(pmd_recipe_get(c, "sim-300", 0, text.data(), text.size(), &size, nullptr), PMD_OK) << pmd_last_error_message();
  std::string recipe(text.data(), size);
  recipe = std::regex_replace(recipe, std::regex("\"name\"\\s*:\\s*\"sim-300\""), "\"name\": \"c-frames\"");
  recipe = std::regex_replace(recipe, std::regex("\"keep_raw_frames\"\\s*:\\s*false"), "\"keep_raw_frames\": true");
  ASSERT_NE(recipe.find("\"keep_raw_frames\": true"), std::string::npos) << recipe;
  ASSERT_EQ(pmd_recipe_put(c, recipe.c_str(), nullptr), PMD_OK) << pmd_last_error_message();

  pmd_client* events_client = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "viewer", &events_client), PMD_OK) << pmd_last_error_message();
  TypedEvents ev;
  int events_rc = -1;
  const int only_results[] = {PMD_EVENT_RESULT};
  std::thread events([&] { events_rc = pmd_watch_events_of(events_client, only_results, 1, until_a_result_of_one_type, &ev); });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // subscribed; the measurement takes seconds
  int64_t id = 0, plain = 0;
  ASSERT_EQ(pmd_start(c, "sim-300-80", "LOT-F", 1, PMD_KIND_SINGLE, "c-frames", &id), PMD_OK) << pmd_last_error_message();
  ASSERT_EQ(pmd_wait(c, id, 300000, nullptr), PMD_OK) << pmd_last_error_message();
  events.join();
  EXPECT_EQ(events_rc, PMD_OK);
  EXPECT_EQ(ev.types, (std::vector<int>{PMD_EVENT_STATE, PMD_EVENT_RESULT})) << "the state it began in, then the result alone";
  EXPECT_EQ(ev.result_of, id);
  const int unknown[] = {77};
  EXPECT_EQ(pmd_watch_events_of(events_client, unknown, 1, until_a_result_of_one_type, &ev), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "types");
  EXPECT_EQ(pmd_watch_events_of(events_client, nullptr, 1, until_a_result_of_one_type, &ev), PMD_E_INVALID_ARGUMENT);
  pmd_close(events_client);

  pmd_frames_transfer* t = nullptr;
  ASSERT_EQ(pmd_frames_transfer_new(64 * 1024, &t), PMD_OK);
  Frames got;
  got.stop_after = 2;
  EXPECT_EQ(pmd_fetch_frames(c, id, t, keep_frame, &got), PMD_E_CANCELLED);
  uint32_t next = 0, count = 0;
  int complete = -1;
  ASSERT_EQ(pmd_frames_transfer_state(t, &next, &count, &complete), PMD_OK);
  EXPECT_EQ(next, 2u);
  EXPECT_EQ(complete, 0);
  got.stop_after = 0;
  ASSERT_EQ(pmd_fetch_frames(c, id, t, keep_frame, &got), PMD_OK) << pmd_last_error_message();
  ASSERT_EQ(pmd_frames_transfer_state(t, &next, &count, &complete), PMD_OK);
  EXPECT_EQ(complete, 1);
  EXPECT_EQ(next, count);
  const std::filesystem::path frames = pmdd.state_dir() / "results" / std::to_string(id) / "frames";
  size_t stored = 0;
  for (const auto& e : std::filesystem::directory_iterator(frames)) stored += e.path().extension() == ".png" ? 1 : 0;
  ASSERT_EQ(got.data.size(), stored);
  ASSERT_EQ(count, stored);
  ASSERT_GT(stored, 2u);
  for (size_t k = 0; k < got.data.size(); ++k) {
    SCOPED_TRACE(got.names[k]);
    ASSERT_EQ(got.names[k].rfind("frames/", 0), 0u);
    EXPECT_TRUE(got.data[k] == read_bytes(pmdd.state_dir() / "results" / std::to_string(id) / got.names[k])) << "bit for bit";
  }

  // Bad input.
  EXPECT_EQ(pmd_fetch_frames(c, id, t, nullptr, &got), PMD_E_INVALID_ARGUMENT);
  EXPECT_EQ(pmd_fetch_frames(c, id + 1, t, keep_frame, &got), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "transfer");
  EXPECT_EQ(pmd_frames_transfer_state(nullptr, &next, nullptr, nullptr), PMD_E_INVALID_ARGUMENT);
  pmd_frames_transfer_free(t);
  ASSERT_EQ(pmd_start(c, "sim-300-80", "LOT-F", 2, PMD_KIND_SINGLE, nullptr, &plain), PMD_OK) << pmd_last_error_message();
  ASSERT_EQ(pmd_wait(c, plain, 300000, nullptr), PMD_OK) << pmd_last_error_message();
  ASSERT_EQ(pmd_frames_transfer_new(0, &t), PMD_OK);
  Frames none;
  EXPECT_EQ(pmd_fetch_frames(c, plain, t, keep_frame, &none), PMD_E_REFUSED);
  EXPECT_EQ(last_error().fault_code, 409u) << pmd_last_error_message();
  EXPECT_TRUE(none.data.empty());
  pmd_frames_transfer_free(t);
  pmd_frames_transfer_free(nullptr);
  pmd_close(c);
}

// Strings that are not UTF-8, through every kind of string argument: each
// refused before it is sent, naming the parameter, and nothing stored
// changed (no measurement, no recipe, the config as it was).
TEST(SdkCApi, StringsThatAreNotUtf8AreRefusedByNameAndStoreNothing) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  pmd_client* c = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "admin", &c), PMD_OK) << pmd_last_error_message();
  size_t recipes_before = 0;
  pmd_recipe_summary rs[16];
  ASSERT_EQ(pmd_recipe_list(c, rs, 16, &recipes_before), PMD_OK) << pmd_last_error_message();
  std::vector<char> config(1 << 16);
  size_t config_size = 0;
  ASSERT_EQ(pmd_config_get(c, 0, config.data(), config.size(), &config_size, nullptr, 0), PMD_OK) << pmd_last_error_message();
  const std::string config_before(config.data(), config_size);

  const char* bad = "W\xff\xfe";         // bytes that start no character
  const char* overlong = "\xc0\xaf";      // '/' in two bytes
  const char* surrogate = "\xed\xa0\x80"; // U+D800
  int64_t id = 0;
  struct Case {
    const char* what;
    int rc;
    const char* field;
  };
  std::vector<Case> got;
  got.push_back({"start wafer_id", pmd_start(c, bad, "", 0, PMD_KIND_SINGLE, nullptr, &id), "wafer_id"});
  got.push_back({"start lot", pmd_start(c, "sim-300-80", overlong, 0, PMD_KIND_SINGLE, nullptr, &id), "lot"});
  got.push_back({"start recipe", pmd_start_request(c, "sim-300-80", "", 0, PMD_KIND_SINGLE, surrogate, 0, "r", &id), "recipe"});
  got.push_back({"start request_id", pmd_start_request(c, "sim-300-80", "", 0, PMD_KIND_SINGLE, nullptr, 0, bad, &id), "request_id"});
  uint32_t version = 0;
  const std::string bad_recipe = std::string("{\"name\": \"") + bad + "\"}";
  got.push_back({"recipe put", pmd_recipe_put(c, bad_recipe.c_str(), &version), "json"});
  int valid = -1;
  got.push_back({"recipe validate", pmd_recipe_validate(c, bad_recipe.c_str(), &valid), "json"});
  got.push_back({"recipe delete", pmd_recipe_delete(c, bad), "name"});
  size_t size = 0;
  got.push_back({"recipe get", pmd_recipe_get(c, bad, 0, config.data(), config.size(), &size, nullptr), "name"});
  const std::string bad_config = std::string("{\"plc\": false, \"x\": \"") + bad + "\"}";
  got.push_back({"config set", pmd_config_set(c, bad_config.c_str(), nullptr, 0, nullptr, 0, nullptr, 0, nullptr, 0), "json"});
  got.push_back({"calibration activate", pmd_calibration_activate(c, overlong, nullptr), "id"});
  pmd_measurement_filter f{};
  f.wafer_id = bad;
  pmd_measurement list[2];
  size_t n = 0;
  got.push_back({"list filter", pmd_list_measurements(c, &f, list, 2, &n), "filter.wafer_id"});
  pmd_map_grid grid;
  got.push_back({"map name", pmd_map_grid_of(c, 1, surrogate, &grid), "name"});
  pmd_client* other = nullptr;
  got.push_back({"connect target", pmd_connect(bad, nullptr, nullptr, nullptr, &other), "target"});
  const int64_t views[3] = {1, 2, 3};
  pmd_fit_result fit{};
  got.push_back({"fit camera_json", pmd_calibration_fit(c, views, 3, bad, nullptr, 0, 0, 0, &fit), "camera_json"});
  got.push_back({"fit label", pmd_calibration_fit(c, views, 3, nullptr, overlong, 0, 0, 0, &fit), "label"});
  for (const Case& k : got) {
    SCOPED_TRACE(k.what);
    EXPECT_EQ(k.rc, PMD_E_INVALID_ARGUMENT) << pmd_last_error_message();
    // The last error is the last call's: check the field with a fresh one.
  }
  EXPECT_EQ(pmd_start(c, bad, "", 0, PMD_KIND_SINGLE, nullptr, &id), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "wafer_id");
  EXPECT_NE(std::string(last_error().reason).find("not UTF-8"), std::string::npos) << last_error().reason;
  EXPECT_EQ(pmd_config_set(c, bad_config.c_str(), nullptr, 0, nullptr, 0, nullptr, 0, nullptr, 0), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "json");
  EXPECT_EQ(pmd_list_measurements(c, &f, list, 2, &n), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "filter.wafer_id");
  EXPECT_EQ(other, nullptr);

  // Nothing stored changed, and the daemon serves.
  size_t recipes_after = 0, measurements = 0;
  ASSERT_EQ(pmd_recipe_list(c, rs, 16, &recipes_after), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(recipes_after, recipes_before);
  ASSERT_EQ(pmd_list_measurements(c, nullptr, list, 2, &measurements), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(measurements, 0u);
  ASSERT_EQ(pmd_config_get(c, 0, config.data(), config.size(), &config_size, nullptr, 0), PMD_OK);
  EXPECT_EQ(std::string(config.data(), config_size), config_before);
  // A fit of views that do not exist: the daemon names the first, and
  // stores no calibration; NULL ids with a count and a NULL result are the
  // library's own refusals.
  size_t cals_before = 0;
  pmd_calibration cals[8];
  ASSERT_EQ(pmd_calibration_list(c, cals, 8, &cals_before), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(pmd_calibration_fit(c, views, 3, nullptr, "x", 0, 0, 0, &fit), PMD_E_INVALID_ARGUMENT);
  EXPECT_EQ(last_error().fault_code, 412u) << pmd_last_error_message();
  EXPECT_STREQ(last_error().field, "view_ids[0]");
  EXPECT_EQ(pmd_calibration_fit(c, views, 2, nullptr, nullptr, 0, 0, 0, &fit), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "view_ids");
  EXPECT_EQ(pmd_calibration_fit(c, nullptr, 3, nullptr, nullptr, 0, 0, 0, &fit), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "view_ids");
  EXPECT_EQ(pmd_calibration_fit(c, views, 3, nullptr, nullptr, 0, 0, 0, nullptr), PMD_E_INVALID_ARGUMENT);
  pmd_camera_fit_result cam{};
  char camera_json[64];
  size_t camera_size = 0;
  EXPECT_EQ(pmd_calibration_fit_camera(c, views, 1, 9, 6, 25.0, 1, 0, &cam, camera_json, sizeof camera_json, &camera_size),
            PMD_E_INVALID_ARGUMENT);
  EXPECT_EQ(last_error().fault_code, 412u) << pmd_last_error_message();
  EXPECT_STREQ(last_error().field, "view_ids[0]");
  EXPECT_EQ(pmd_calibration_fit_camera(c, views, 3, 9, 6, 25.0, 0, 0, nullptr, nullptr, 0, nullptr), PMD_E_INVALID_ARGUMENT);
  EXPECT_EQ(pmd_calibration_fit_camera(c, views, 3, 9, 6, 25.0, 0, 0, &cam, nullptr, 8, nullptr), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "camera_json");
  size_t cals_after = 0;
  ASSERT_EQ(pmd_calibration_list(c, cals, 8, &cals_after), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(cals_after, cals_before);
  // Valid UTF-8 beyond ASCII passes the check (the daemon then judges it).
  EXPECT_EQ(pmd_start(c, "W\xc3\xa9", "", 0, PMD_KIND_SINGLE, nullptr, &id), PMD_E_INVALID_ARGUMENT);
  EXPECT_STREQ(last_error().field, "wafer_id");
  EXPECT_EQ(last_error().fault_code, 403u) << "refused by pmdd (printable ASCII), not by the UTF-8 check: " << pmd_last_error_message();
  pmd_close(c);
}

}  // namespace
