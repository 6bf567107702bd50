#include "pmdctl/plc_view.hpp"

#include <modbus.h>

#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <thread>

#include <nlohmann/json.hpp>

#include "pmd/protocol/plc_registers.hpp"

namespace pmdctl {
namespace {

namespace plc = pmd::plc;
using nlohmann::json;

struct Registers {
  std::uint8_t coils[plc::kCoils] = {}, dis[plc::kDis] = {};
  std::uint16_t hrs[plc::kHrs] = {}, irs[plc::kIrs] = {};
};

std::string text(const std::uint16_t* r, int count) {
  std::string s;
  for (int i = 0; i < count; ++i)
    for (int shift : {8, 0}) {
      const char c = static_cast<char>((r[i] >> shift) & 0xFF);
      if (c == 0) return s;
      s += (c >= 0x20 && c < 0x7F) ? c : '?';
    }
  return s;
}

json f32(const std::uint16_t* r, bool cdab) {
  const std::uint32_t u = cdab ? (std::uint32_t{r[1]} << 16 | r[0]) : (std::uint32_t{r[0]} << 16 | r[1]);
  float f;
  std::memcpy(&f, &u, 4);
  return std::isnan(f) ? json(nullptr) : json(static_cast<double>(f));
}

json decode(const Registers& g, bool cdab) {
  const int state = g.irs[plc::kIrState];
  const int kind = g.hrs[plc::kHrKind], judgement = g.irs[plc::kIrJudgement];
  return {
      {"coils", {{"start", g.coils[plc::kCoilStart] != 0}, {"abort", g.coils[plc::kCoilAbort] != 0},
                 {"reset_error", g.coils[plc::kCoilResetError] != 0}}},
      {"inputs", {{"ready", g.dis[plc::kDiReady] != 0}, {"busy", g.dis[plc::kDiBusy] != 0}, {"done", g.dis[plc::kDiDone] != 0},
                  {"error", g.dis[plc::kDiError] != 0}, {"wafer_present", g.dis[plc::kDiWaferPresent] != 0},
                  {"calibration_valid", g.dis[plc::kDiCalibrationValid] != 0}}},
      {"parameters", {{"recipe_number", g.hrs[plc::kHrRecipe]}, {"slot", g.hrs[plc::kHrSlot]},
                      {"wafer_id", text(g.hrs + plc::kHrWaferId, plc::kWaferIdRegisters)},
                      {"lot", text(g.hrs + plc::kHrLot, plc::kLotRegisters)},
                      {"kind", kind <= 2 ? json(kind == 0 ? "single" : kind == 1 ? "pre" : "post") : json(kind)}}},
      {"status", {{"state", state < 7 ? json(plc::kStateNames[state]) : json(state)}, {"error_code", g.irs[plc::kIrError]},
                  {"result_counter", g.irs[plc::kIrCounter]}, {"progress_percent", g.irs[plc::kIrProgress]},
                  {"heartbeat", g.irs[plc::kIrHeartbeat]}, {"test_value", f32(g.irs + plc::kIrTestValue, cdab)}}},
      {"result", {{"measurement_id", std::uint32_t{g.irs[plc::kIrMeasurementId]} << 16 | g.irs[plc::kIrMeasurementId + 1]},
                  {"stress_mean_mpa", f32(g.irs + plc::kIrStressMean, cdab)},
                  {"sigma_x_center_mpa", f32(g.irs + plc::kIrSigmaX, cdab)},
                  {"sigma_y_center_mpa", f32(g.irs + plc::kIrSigmaY, cdab)},
                  {"bow_um", f32(g.irs + plc::kIrBow, cdab)},
                  {"warp_um", f32(g.irs + plc::kIrWarp, cdab)},
                  {"radius_m", f32(g.irs + plc::kIrRadius, cdab)},
                  {"judgement", judgement <= 2 ? json(judgement == 0 ? "none" : judgement == 1 ? "pass" : "fail") : json(judgement)}}},
  };
}

// A float32 register pair has about 7 significant digits; more would show
// the binary rounding (123.44999694824219), not the value.
std::string shown(const json& v) {
  if (v.is_null()) return "-";
  if (v.is_string()) return v.get<std::string>();
  if (v.is_number_float()) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.7g", v.get<double>());
    return buf;
  }
  return v.dump();
}

void print(const json& j) {
  for (const char* part : {"inputs", "coils", "status", "parameters", "result"}) {
    std::cout << part << ":";
    for (const auto& [k, v] : j[part].items()) std::cout << "  " << k << "=" << shown(v);
    std::cout << "\n";
  }
}

}  // namespace

int plc_view(const PlcViewArgs& a) {
  const auto colon = a.address.rfind(':');
  int port = 0;
  try {
    port = colon == std::string::npos ? -1 : std::stoi(a.address.substr(colon + 1));
  } catch (...) {
    port = -1;
  }
  if (colon == std::string::npos || port <= 0 || port > 65535) {
    std::cerr << "pmdctl: --plc " << a.address << ": expected HOST:PORT (pmdd's plc.address and plc.port, default 127.0.0.1:1502)\n";
    return 2;
  }
  if (a.word_order != "ABCD" && a.word_order != "CDAB") {
    std::cerr << "pmdctl: --word-order " << a.word_order << ": ABCD or CDAB\n";
    return 2;
  }
  modbus_t* c = modbus_new_tcp(a.address.substr(0, colon).c_str(), port);
  if (c == nullptr) {
    std::cerr << "pmdctl: --plc " << a.address << ": " << std::strerror(errno) << "\n";
    return 2;
  }
  modbus_set_slave(c, a.unit_id);
  modbus_set_response_timeout(c, 2, 0);
  int code = 0;
  if (modbus_connect(c) != 0) {
    std::cerr << "pmdctl: cannot connect to pmdd's PLC server at " << a.address << ": " << modbus_strerror(errno)
              << " (is pmdd running with its \"plc\" server on?)\n";
    code = 3;
  }
  for (int n = 0; code == 0; ++n) {
    Registers g;
    if (modbus_read_bits(c, 0, plc::kCoils, g.coils) != plc::kCoils || modbus_read_input_bits(c, 0, plc::kDis, g.dis) != plc::kDis ||
        modbus_read_registers(c, 0, plc::kHrs, g.hrs) != plc::kHrs ||
        modbus_read_input_registers(c, 0, plc::kIrs, g.irs) != plc::kIrs) {
      std::cerr << "pmdctl: " << a.address << " unit " << a.unit_id << ": " << modbus_strerror(errno) << "\n";
      code = 3;
      break;
    }
    const json j = decode(g, a.word_order == "CDAB");
    if (a.json)
      std::cout << j.dump() << "\n";
    else {
      if (a.watch) std::cout << "--\n";
      print(j);
    }
    std::cout.flush();
    if (!a.watch || (a.count > 0 && n + 1 >= a.count)) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  modbus_close(c);
  modbus_free(c);
  return code;
}

}  // namespace pmdctl
