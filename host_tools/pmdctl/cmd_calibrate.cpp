#include "pmdctl/common.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <span>
#include <sstream>
#include <string>
#include <variant>
#include <vector>

#include <unistd.h>


namespace pmdctl {

namespace fs = std::filesystem;

// Beside the other to_json overloads (a declaration in the anonymous
// namespace would hide them).
json to_json(const pmd::v1::CalibrationInfo& c) {
  json out{{"id", c.id()}, {"label", c.label()}, {"active", c.active()}, {"created_unix_ms", c.created_unix_ms()},
           {"uploaded_unix_ms", c.uploaded_unix_ms()}, {"camera", c.camera()}, {"panel", c.panel()}, {"bytes", c.bytes()},
           {"last_verification", nullptr}};
  if (c.has_last_verification()) {
    const auto& v = c.last_verification();
    out["last_verification"] = {{"passed", v.passed()}, {"measurement_id", v.measurement_id()}, {"time_unix_ms", v.time_unix_ms()},
                                {"radius_error_pct", v.radius_error_pct()}, {"residual_pv_um", v.residual_pv_um()},
                                {"residual_rms_um", v.residual_rms_um()}};
  }
  return out;
}

namespace {


void print_calibration(const pmd::v1::CalibrationInfo& c) {
  std::cout << (c.active() ? "* " : "  ") << c.id() << "  " << (c.label().empty() ? "-" : c.label()) << "\n";
  if (!c.camera().empty())
    std::cout << "    camera " << c.camera() << "  panel " << c.panel() << "  created " << time_text(c.created_unix_ms()) << "  uploaded "
              << time_text(c.uploaded_unix_ms()) << "  " << c.bytes() << " bytes\n";
  if (c.has_last_verification()) {
    const auto& v = c.last_verification();
    char line[200];
    std::snprintf(line, sizeof line, "    verified %s: %s (radius %+.4f %%, PV %.4f um, RMS %.4f um; measurement %lld)\n",
                  time_text(v.time_unix_ms()).c_str(), v.passed() ? "PASS" : "NOT PASSED", v.radius_error_pct(), v.residual_pv_um(),
                  v.residual_rms_um(), static_cast<long long>(v.measurement_id()));
    std::cout << line;
  }
}

int cmd_calibration_list(const Globals& g) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto l = (*c)->list_calibrations();
  if (!l) return report(g, l.error());
  if (g.json) {
    json arr = json::array();
    for (const auto& x : *l) arr.push_back(to_json(x));
    std::cout << json{{"ok", true}, {"calibrations", arr}}.dump(2) << "\n";
  } else {
    for (const auto& x : *l) print_calibration(x);
  }
  return kOk;
}

int cmd_calibration_upload(const Globals& g, const std::string& file, const std::string& label, bool activate) {
  auto bytes = read_file(file);
  if (!bytes) return usage_error(g, bytes.error().message);
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->upload_calibration(*bytes, label.empty() ? std::filesystem::path(file).filename().string() : label, activate);
  if (!r) return report(g, r.error(), "upload " + file);
  if (g.json) {
    std::cout << json{{"ok", true}, {"created", r->created()}, {"calibration", to_json(r->calibration())}}.dump(2) << "\n";
  } else {
    std::cout << "calibration " << r->calibration().id() << (r->created() ? " stored" : " was already stored")
              << (r->calibration().active() ? ", active" : "") << "\n";
  }
  return kOk;
}

int cmd_calibration_activate(const Globals& g, const std::string& id) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  auto r = (*c)->activate_calibration(id);
  if (!r) return report(g, r.error(), "activate " + id);
  if (g.json)
    std::cout << json{{"ok", true}, {"calibration", to_json(*r)}}.dump(2) << "\n";
  else
    std::cout << "calibration " << r->id() << " active: measurements started from now on use it\n";
  return kOk;
}

struct VerifyArgs {
  std::string calibration_id, recipe;
  double radius_mm = 0, aperture_mm = 0, nominal_z_mm = 0, grid_mm = 0, edge_exclusion_mm = 0;
  std::optional<double> max_radius_error_pct, max_pv_um, max_rms_um;
  int timeout_s = 900;
};

int cmd_calibration_verify(const Globals& g, const VerifyArgs& a) {
  auto c = connect(g);
  if (!c) return report(g, c.error());
  if (!serves(**c, "calibration.verify")) return not_served(g, **c, "Calibration.Verify", "calibration.verify");
  pmd::v1::VerifyCalibrationRequest req;
  req.set_calibration_id(a.calibration_id);
  req.set_radius_mm(a.radius_mm);
  req.set_aperture_mm(a.aperture_mm);
  req.set_nominal_z_mm(a.nominal_z_mm);
  req.set_grid_mm(a.grid_mm);
  req.set_edge_exclusion_mm(a.edge_exclusion_mm);
  if (a.max_radius_error_pct) req.set_max_radius_error_pct(*a.max_radius_error_pct);
  if (a.max_pv_um) req.set_max_pv_um(*a.max_pv_um);
  if (a.max_rms_um) req.set_max_rms_um(*a.max_rms_um);
  req.set_recipe(a.recipe);
  if (!g.json) std::cerr << "measuring the reference sphere (R " << a.radius_mm << " mm, " << a.aperture_mm << " mm) ...\n";
  auto r = (*c)->verify_calibration(req, std::chrono::seconds(a.timeout_s));
  if (!r) return report(g, r.error(), "verify");
  if (g.json) {
    json exceeded = json::array();
    for (const auto& e : r->exceeded()) exceeded.push_back(e);
    std::cout << json{{"ok", true}, {"passed", r->passed()}, {"calibration_id", r->calibration_id()},
                      {"measurement_id", r->measurement_id()}, {"nominal_radius_mm", r->nominal_radius_mm()},
                      {"measured_radius_mm", r->measured_radius_mm()}, {"radius_error_pct", r->radius_error_pct()},
                      {"residual_pv_um", r->residual_pv_um()}, {"residual_rms_um", r->residual_rms_um()}, {"nodes", r->nodes()},
                      {"exceeded", exceeded}, {"verification", json::parse(r->verification_json(), nullptr, false)}}
                     .dump(2)
              << "\n";
  } else {
    char line[256];
    std::snprintf(line, sizeof line, "reference sphere: radius %.3f mm for %.3f mm (%+.4f %%), residual PV %.4f um, RMS %.4f um over %llu nodes",
                  r->measured_radius_mm(), r->nominal_radius_mm(), r->radius_error_pct(), r->residual_pv_um(), r->residual_rms_um(),
                  static_cast<unsigned long long>(r->nodes()));
    std::cout << line << "\n"
              << "calibration " << r->calibration_id() << "; measurement " << r->measurement_id()
              << " (its maps: results show " << r->measurement_id() << ")\n";
    if (r->passed()) {
      std::cout << "PASS\n";
    } else {
      std::cout << "NOT PASSED:";
      for (const auto& e : r->exceeded()) std::cout << " " << e;
      std::cout << "\n";
    }
  }
  return r->passed() ? kOk : kNotPassed;
}

// calibrate screen: the mirror poses captured one by one (or the views
// given), then the fit on the tool and the new calibration stored.
struct ScreenArgs {
  std::string recipe = "calibration-pose", wafer_id = "mirror-pose-{k}", camera, label, out;
  int poses = 6, stride = 0, timeout_s = 600;
  std::vector<std::int64_t> views;
  bool no_sag = false, no_prompt = false;
};

// "{k}" in the wafer id template replaced by the pose number.
std::string pose_wafer_id(const std::string& pattern, int k) {
  std::string id = pattern;
  if (const auto at = id.find("{k}"); at != std::string::npos) id.replace(at, 3, std::to_string(k));
  return id;
}

// What a capture of one calibration view needs: the recipe, the wafer id
// pattern, how long to wait, and what the engineer is asked to do.
struct ViewCapture {
  std::string recipe, wafer_id, ask;
  int count = 0, timeout_s = 600;
};

// One view captured (after the engineer placed the target, when asked):
// its measurement id, or the exit code of what went wrong.
std::variant<std::int64_t, int> capture_view(const Globals& g, pmd::Client& c, const ViewCapture& a, int k, bool prompt, json& captured) {
  const std::string id = pose_wafer_id(a.wafer_id, k);
  if (prompt) {
    std::cerr << a.ask << " " << k << " of " << a.count << ", then press Enter ";
    std::string line;
    if (!std::getline(std::cin, line)) return usage_error(g, "stopped before pose " + std::to_string(k) + ": nothing fitted");
  }
  pmd::StartOptions o;
  o.wafer_id = id;
  o.recipe = a.recipe;
  o.kind = pmd::v1::MEASUREMENT_KIND_SINGLE;
  auto m = c.start(o);
  if (!m) return report(g, m.error(), "capture view " + std::to_string(k));
  auto done = c.wait(m->id(), std::chrono::seconds(a.timeout_s));
  if (!done) return report(g, done.error(), "capture view " + std::to_string(k));
  if (done->state() != pmd::v1::MEASUREMENT_STATE_DONE) {
    if (g.json)
      std::cout << json{{"ok", false}, {"exit_code", kFailed}, {"view", k}, {"captured", captured}, {"measurement", to_json(*done)}}.dump(2) << "\n";
    else
      std::cerr << "pmdctl: capture of view " << k << " failed: measurement " << done->id() << ": " << done->error_code() << " "
                << done->error_name() << ": " << done->error_message() << "; nothing fitted\n";
    return kFailed;
  }
  // The view's coverage: how much of the image decoded.
  double valid = 0, pixels = 0;
  if (auto sm = c.summary(done->id())) {
    const json j = json::parse(sm->summary_json(), nullptr, false);
    if (j.is_object() && j.contains("decode")) {
      valid = j["decode"].value("valid", 0.0);
      pixels = j["decode"].value("pixels", 0.0);
    }
  }
  captured.push_back({{"pose", k}, {"wafer_id", id}, {"measurement_id", done->id()}, {"valid", valid}, {"pixels", pixels}});
  return done->id();
}

int print_fit(const Globals& g, const pmd::v1::FitCalibrationResponse& r, const json& captured) {
  if (g.json) {
    json per = json::array();
    for (const auto& v : r.views())
      per.push_back({{"measurement_id", v.measurement_id()}, {"pixels", v.pixels()}, {"valid", v.valid()},
                     {"correspondences", v.correspondences()}, {"residual_rms_mm", v.residual_rms_mm()},
                     {"residual_rms_px", v.residual_rms_px()}, {"normal_std_deg", v.normal_std_deg()}});
    json warnings = json::array();
    for (const auto& w : r.warnings()) warnings.push_back(w);
    auto vec = [](const auto& f) { return json(std::vector<double>(f.begin(), f.end())); };
    std::cout << json{{"ok", true}, {"created", r.created()}, {"calibration", to_json(r.calibration())}, {"captured", captured},
                      {"views", per}, {"screen_translation_mm", vec(r.screen_translation_mm())},
                      {"screen_translation_std_mm", vec(r.screen_translation_std_mm())},
                      {"screen_rotation_std_deg", vec(r.screen_rotation_std_deg())}, {"sag_pv_mm", r.sag_pv_mm()},
                      {"seconds", r.seconds()}, {"warnings", warnings}}
                     .dump(2)
              << "\n";
    return kOk;
  }
  for (const auto& v : r.views()) {
    char line[200];
    std::snprintf(line, sizeof line, "  measurement %lld: %llu correspondences, residual RMS %.4f mm = %.3f screen px; normal +- %.5f deg\n",
                  static_cast<long long>(v.measurement_id()), static_cast<unsigned long long>(v.correspondences()), v.residual_rms_mm(),
                  v.residual_rms_px(), v.normal_std_deg());
    std::cout << line;
  }
  if (r.screen_translation_mm_size() == 3 && r.screen_translation_std_mm_size() == 3 && r.screen_rotation_std_deg_size() == 3) {
    char line[300];
    std::snprintf(line, sizeof line, "screen t_sc (%.3f, %.3f, %.3f) mm +- (%.4f, %.4f, %.4f); rotation +- (%.5f, %.5f, %.5f) deg; sag PV %.3f mm; %.1f s\n",
                  r.screen_translation_mm(0), r.screen_translation_mm(1), r.screen_translation_mm(2), r.screen_translation_std_mm(0),
                  r.screen_translation_std_mm(1), r.screen_translation_std_mm(2), r.screen_rotation_std_deg(0), r.screen_rotation_std_deg(1),
                  r.screen_rotation_std_deg(2), r.sag_pv_mm(), r.seconds());
    std::cout << line;
  }
  for (const auto& w : r.warnings()) std::cerr << "warning: " << w << "\n";
  std::cout << "calibration " << r.calibration().id() << (r.created() ? " stored" : " was already stored")
            << ", not active: pmdctl calibrate activate " << r.calibration().id() << " (admin)\n";
  return kOk;
}

int cmd_calibration_screen(const Globals& g, const ScreenArgs& a) {
  std::string camera_json;
  if (!a.camera.empty()) {
    auto bytes = read_file(a.camera);
    if (!bytes) return usage_error(g, bytes.error().message);
    camera_json = *bytes;
  }
  auto c = connect(g);
  if (!c) return report(g, c.error());
  if (!serves(**c, "calibration.fit")) return not_served(g, **c, "Calibration.Fit", "calibration.fit");
  std::vector<std::int64_t> views = a.views;
  json captured = json::array();
  // Captured here unless the views are given.
  const bool prompt = !a.no_prompt && a.views.empty() && ::isatty(STDIN_FILENO) != 0;
  const ViewCapture vc{a.recipe, a.wafer_id, "place the mirror in pose (tilted 3-5 deg, about another axis than the last; docs/calibration.md step 2)",
                       a.poses, a.timeout_s};
  for (int k = 1; a.views.empty() && k <= a.poses; ++k) {
    auto got = capture_view(g, **c, vc, k, prompt, captured);
    if (const int* code = std::get_if<int>(&got)) return *code;
    views.push_back(std::get<std::int64_t>(got));
    const json& v = captured.back();
    if (!g.json)
      std::cout << "pose " << k << ": measurement " << views.back() << ", "
                << fixed(v["pixels"].get<double>() > 0 ? 100.0 * v["valid"].get<double>() / v["pixels"].get<double>() : 0.0, 1)
                << " % of the image decoded" << std::endl;
  }
  pmd::v1::FitCalibrationRequest req;
  for (const std::int64_t v : views) req.add_view_ids(v);
  req.set_camera_json(camera_json);
  req.set_label(a.label);
  req.set_stride_px(static_cast<std::uint32_t>(a.stride));
  req.set_no_sag(a.no_sag);
  if (!g.json) std::cerr << "fitting the screen from " << views.size() << " poses ...\n";
  auto r = (*c)->fit_calibration(req, std::chrono::seconds(a.timeout_s));
  if (!r) return report(g, r.error(), "fit");
  if (!a.out.empty()) {
    std::ofstream f(a.out, std::ios::binary | std::ios::trunc);
    f << r->calibration_json();
    if (!f.flush()) return usage_error(g, "--out " + a.out + ": cannot write (the calibration " + r->calibration().id() + " is stored on the tool)");
  }
  return print_fit(g, *r, captured);
}

// calibrate camera: board views captured one by one (each checked: its
// corners and how much of the image they span), then the intrinsics fitted
// on the tool and camera.json written here.
struct CameraArgs {
  std::string recipe = "calibration-pose", wafer_id = "board-{k}", board = "9x6", out = "camera.json";
  double square_mm = 25;
  int views_wanted = 12, timeout_s = 600;
  std::vector<std::int64_t> views;
  bool no_prompt = false;
};

int print_camera_fit(const Globals& g, const pmd::v1::FitCalibrationResponse& r, const std::string& out, const json& captured) {
  if (g.json) {
    json per = json::array();
    for (const auto& v : r.views())
      per.push_back({{"measurement_id", v.measurement_id()}, {"corners", v.corners()}, {"coverage", v.coverage()}, {"rms_px", v.residual_rms_px()}});
    auto vec = [](const auto& f) { return json(std::vector<double>(f.begin(), f.end())); };
    std::cout << json{{"ok", true}, {"captured", captured}, {"views", per}, {"intrinsics", vec(r.intrinsics())},
                      {"intrinsics_std", vec(r.intrinsics_std())}, {"rms_px", r.camera_rms_px()}, {"camera_json", out}}
                     .dump(2)
              << "\n";
    return kOk;
  }
  if (r.intrinsics_size() == 4 && r.intrinsics_std_size() == 4) {
    char line[300];
    std::snprintf(line, sizeof line, "camera: fx %.2f +- %.2f  fy %.2f +- %.2f  cx %.2f +- %.2f  cy %.2f +- %.2f px; RMS reprojection %.3f px\n",
                  r.intrinsics(0), r.intrinsics_std(0), r.intrinsics(1), r.intrinsics_std(1), r.intrinsics(2), r.intrinsics_std(2),
                  r.intrinsics(3), r.intrinsics_std(3), r.camera_rms_px());
    std::cout << line;
  }
  for (const auto& w : r.warnings()) std::cerr << "warning: " << w << "\n";
  std::cout << "wrote " << out << ": pmdctl calibrate screen --camera " << out << "\n";
  return kOk;
}

int cmd_calibration_camera(const Globals& g, const CameraArgs& a) {
  int cols = 0, rows = 0;
  char x = 0;
  std::istringstream is(a.board);
  if (!(is >> cols >> x >> rows) || (x != 'x' && x != 'X') || !is.eof()) return usage_error(g, "--board: must be COLSxROWS inner corners, e.g. 9x6");
  auto c = connect(g);
  if (!c) return report(g, c.error());
  if (!serves(**c, "calibration.fit")) return not_served(g, **c, "Calibration.Fit", "calibration.fit");
  auto fit_request = [&](const std::vector<std::int64_t>& ids, bool check_only) {
    pmd::v1::FitCalibrationRequest req;
    for (const std::int64_t v : ids) req.add_view_ids(v);
    req.set_kind(pmd::v1::FIT_KIND_CAMERA);
    req.set_board_cols(static_cast<std::uint32_t>(cols));
    req.set_board_rows(static_cast<std::uint32_t>(rows));
    req.set_board_square_mm(a.square_mm);
    req.set_check_only(check_only);
    return req;
  };
  std::vector<std::int64_t> views = a.views;
  json captured = json::array();
  const bool prompt = !a.no_prompt && a.views.empty() && ::isatty(STDIN_FILENO) != 0;
  const ViewCapture vc{a.recipe, a.wafer_id, "place the board in view (another place and tilt of the field; docs/calibration.md step 1)",
                       a.views_wanted, a.timeout_s};
  for (int k = 1; a.views.empty() && k <= a.views_wanted; ++k) {
    auto got = capture_view(g, **c, vc, k, prompt, captured);
    if (const int* code = std::get_if<int>(&got)) return *code;
    const std::int64_t id = std::get<std::int64_t>(got);
    auto checked = (*c)->fit_calibration(fit_request({id}, true), std::chrono::seconds(a.timeout_s));
    if (!checked) return report(g, checked.error(), "check view " + std::to_string(k));
    const auto& v = checked->views(0);
    captured.back()["corners"] = v.corners();
    captured.back()["coverage"] = v.coverage();
    if (!g.json)
      std::cout << "view " << k << ": measurement " << id << ", "
                << (v.corners() > 0 ? std::to_string(v.corners()) + " board corners over " + fixed(100.0 * v.coverage(), 1) + " % of the image"
                                    : std::string("no board found: place it again"))
                << std::endl;
    if (v.corners() > 0)
      views.push_back(id);
    else if (prompt)
      --k;  // the same view again, placed anew
  }
  if (!g.json) std::cerr << "fitting the camera from " << views.size() << " views ...\n";
  auto r = (*c)->fit_calibration(fit_request(views, false), std::chrono::seconds(a.timeout_s));
  if (!r) return report(g, r.error(), "fit");
  std::ofstream f(a.out, std::ios::binary | std::ios::trunc);
  f << r->camera_json();
  if (!f.flush()) return usage_error(g, "--out " + a.out + ": cannot write");
  return print_camera_fit(g, *r, a.out, captured);
}

}  // namespace

void add_calibrate_commands(CLI::App& app, const Globals& g, int* code) {
  auto* calibrate = app.add_subcommand("calibrate", "the tool's calibration files (docs/calibration.md makes them)");
  calibrate->require_subcommand(1);
  calibrate->add_subcommand("list", "stored calibrations, newest first; * marks the active one")->callback([&g, code] {
    *code = cmd_calibration_list(g);
  });
  struct Args {
    std::string file, label, id;
    bool activate = false;
  };
  auto a = std::make_shared<Args>();
  auto* cupload = calibrate->add_subcommand("upload", "store a calibration.json on the tool (admin)");
  cupload->add_option("FILE", a->file, "calibration.json from pmd-lab calibrate")->required();
  cupload->add_option("--label", a->label, "for people (default: the file's name)");
  cupload->add_flag("--activate", a->activate, "make it the active one once stored");
  cupload->callback([&g, code, a] { *code = cmd_calibration_upload(g, a->file, a->label, a->activate); });
  auto* cactivate = calibrate->add_subcommand("activate", "make a stored calibration the one measurements use (admin)");
  cactivate->add_option("ID", a->id, "its id (calibrate list)")->required();
  cactivate->callback([&g, code, a] { *code = cmd_calibration_activate(g, a->id); });
  auto va = std::make_shared<VerifyArgs>();
  auto* cverify = calibrate->add_subcommand("verify", "measure the reference sphere on the pins and judge the calibration (engineer; step 5)");
  cverify->add_option("--radius-mm", va->radius_mm, "the sphere's nominal radius; > 0 concave (centre above), < 0 convex")->required();
  cverify->add_option("--aperture-mm", va->aperture_mm, "its reflecting diameter to reconstruct")->required();
  cverify->add_option("--nominal-z-mm", va->nominal_z_mm, "its apex height over the support plane (default 0)");
  cverify->add_option("--calibration", va->calibration_id, "a stored calibration's id (default: the active one)");
  cverify->add_option("--recipe", va->recipe, "the recipe whose fringes and exposure are used (default sim-300)");
  cverify->add_option("--grid-mm", va->grid_mm, "node spacing (default: the recipe's)");
  cverify->add_option("--edge-exclusion-mm", va->edge_exclusion_mm, "band at the sphere's edge left out (default: the recipe's)");
  cverify->add_option("--max-radius-error-pct", va->max_radius_error_pct, "tolerance on |R - nominal| / |nominal| (default 0.1)");
  cverify->add_option("--max-pv-um", va->max_pv_um, "tolerance on the residual peak-to-valley (default 0.48)");
  cverify->add_option("--max-rms-um", va->max_rms_um, "tolerance on the residual RMS (default 0.045)");
  cverify->add_option("--timeout", va->timeout_s, "seconds to wait for the measurement (default 900); pmdd aborts it after")
      ->check(CLI::Range(1, 86400));
  cverify->callback([&g, code, va] { *code = cmd_calibration_verify(g, *va); });
  auto ca = std::make_shared<CameraArgs>();
  auto* ccamera = calibrate->add_subcommand(
      "camera", "capture board views with the tool's camera and fit its intrinsics on the tool; writes camera.json (engineer; step 1)");
  ccamera->add_option("--board", ca->board, "the checkerboard's inner corners, COLSxROWS (default 9x6)");
  ccamera->add_option("--square-mm", ca->square_mm, "its square size (default 25)")->check(CLI::PositiveNumber);
  ccamera->add_option("--views", ca->views_wanted, "how many views to capture (default 12; at least 3)")->check(CLI::Range(3, 50));
  ccamera->add_option("--recipe", ca->recipe, "a capture-only recipe (default calibration-pose)");
  ccamera->add_option("--wafer-id", ca->wafer_id, "each view's wafer id, {k} its number (default board-{k}; the simulated tool: sim-board-{k})");
  ccamera->add_option("--view", ca->views, "a view captured before (its measurement id; repeat): fit these, capture none");
  ccamera->add_option("--out", ca->out, "camera.json to write (default camera.json)");
  ccamera->add_flag("--no-prompt", ca->no_prompt, "capture each view at once, without waiting for Enter");
  ccamera->add_option("--timeout", ca->timeout_s, "seconds to wait for each capture and for the fit (default 600)")->check(CLI::Range(1, 86400));
  ccamera->callback([&g, code, ca] { *code = cmd_calibration_camera(g, *ca); });
  auto sa = std::make_shared<ScreenArgs>();
  auto* cscreen = calibrate->add_subcommand(
      "screen", "capture the mirror poses with the tool and fit the screen on it; stored, not active (engineer; steps 2-4)");
  cscreen->add_option("--poses", sa->poses, "how many mirror poses to capture (default 6; at least 3)")->check(CLI::Range(3, 50));
  cscreen->add_option("--recipe", sa->recipe, "a capture-only recipe (docs/recipes.md \"Capture only\"; default calibration-pose)");
  cscreen->add_option("--wafer-id", sa->wafer_id,
                      "each pose's wafer id, {k} its number (default mirror-pose-{k}; the simulated tool: sim-mirror-{k})");
  cscreen->add_option("--view", sa->views, "a pose captured before (its measurement id; repeat): fit these, capture none");
  cscreen->add_option("--camera", sa->camera, "camera.json of step 1 (default: the active calibration's camera)");
  cscreen->add_option("--label", sa->label, "for people");
  cscreen->add_option("--out", sa->out, "also write the calibration.json here");
  cscreen->add_option("--stride", sa->stride, "every N-th camera pixel (default 2)")->check(CLI::Range(1, 64));
  cscreen->add_flag("--no-sag", sa->no_sag, "do not fit the screen sag (eq. 6)");
  cscreen->add_flag("--no-prompt", sa->no_prompt, "capture each pose at once, without waiting for Enter (a stage that places the mirror)");
  cscreen->add_option("--timeout", sa->timeout_s, "seconds to wait for each capture and for the fit (default 600)")->check(CLI::Range(1, 86400));
  cscreen->callback([&g, code, sa] { *code = cmd_calibration_screen(g, *sa); });
}

}  // namespace pmdctl
