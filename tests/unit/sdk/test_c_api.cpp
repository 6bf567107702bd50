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
#include <vector>

#include <gtest/gtest.h>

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

}  // namespace
