// pmd-lab calibrate camera | screen (docs/calibration.md).
//
//   pmd-lab calibrate camera --board COLSxROWS --square-mm S --out camera.json IMAGE...
//   pmd-lab calibrate camera --charuco COLSxROWS --square-mm S --marker-mm M [--dictionary D] --out camera.json IMAGE...
//   pmd-lab calibrate screen --camera camera.json --pose DATASET --pose DATASET [--pose ...]
//                            --out calibration.json [--stage DATASET --flat-thickness-mm T [--fiducials F]]
//                            [--joint]
//
// `screen` decodes every mirror-pose dataset, runs the section 3 calibration
// (closed form, inverse ray-trace adjustment, screen sag), optionally the
// stage frame from a reference flat, and writes calibration.json plus a
// directory of residual pictures next to it. Nothing is written unless the
// whole calibration succeeds.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <numbers>
#include <sstream>

#include "pmd-lab/plot_files.hpp"
#include "base/version.hpp"
#include "dataset/calibration_assembly.hpp"
#include "dataset/calibration_file.hpp"
#include "dataset/charuco.hpp"
#include "dataset/dataset.hpp"
#include "dataset/files.hpp"
#include "dataset/images.hpp"
#include "json/json_fields.hpp"
#include "metrology/calibration/camera_intrinsics.hpp"
#include "metrology/calibration/joint.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "metrology/calibration/stage.hpp"
#include "pmd-lab/commands.hpp"
#include "pipeline/screen_fit.hpp"


namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

constexpr double kRad2Deg = 180.0 / std::numbers::pi;

std::string fmt(double v, int prec = 4) {
  std::ostringstream os;
  os.precision(prec);
  os << v;
  return os.str();
}

// ---------------------------------------------------------------- camera

struct CameraArgs {
  std::string board, charuco, dictionary = "5x5_100", out;
  double square_mm = 0, marker_mm = 0;
  std::vector<std::string> images;
  bool fix_k3 = false, square_pixels = false;
  int min_images = 4;
};

// "COLSxROWS" into two counts; `what` says what they count in the message.
Status parse_pair(const std::string& s, const std::string& option, const char* what, int& a, int& b) {
  char x = 0;
  std::istringstream is(s);
  if (!(is >> a >> x >> b) || (x != 'x' && x != 'X') || !is.eof())
    return invalid(option, std::string("must be COLSxROWS (") + what + ")");
  return Status::Ok();
}

Expected<CheckerboardSpec> parse_board(const std::string& s, double square_mm) {
  CheckerboardSpec b;
  PMD_TRY(parse_pair(s, "--board", "inner corners, e.g. 9x6", b.cols, b.rows));
  b.square_mm = square_mm;
  PMD_TRY(validate(b));
  return b;
}

Expected<CharucoSpec> parse_charuco(const CameraArgs& a) {
  CharucoSpec b;
  PMD_TRY(parse_pair(a.charuco, "--charuco", "squares, e.g. 12x9", b.squares_x, b.squares_y));
  b.square_mm = a.square_mm;
  b.marker_mm = a.marker_mm;
  b.dictionary = a.dictionary;
  if (Status st = validate(b); !st.ok()) {
    // validate() names CharucoSpec's fields; the user typed options.
    Error e = st.error();
    for (const auto& [field, option] : {std::pair<std::string, std::string>{"marker_mm", "--marker-mm"},
                                        {"square_mm", "--square-mm"},
                                        {"dictionary", "--dictionary"},
                                        {"squares_x", "--charuco"},
                                        {"squares_y", "--charuco"}})
      if (e.field == field) e.field = option;
    return e;
  }
  return b;
}

// A ChArUco board's corners in every image (partial views count), then
// the same fit as the checkerboard's from the corners found.
Expected<CameraCalibration> calibrate_charuco(std::span<const BoardImage> images, const CharucoSpec& board,
                                              const CameraCalibrationOptions& o) {
  if (images.empty()) return invalid("IMAGE", "no board images given");
  std::vector<BoardCorners> views;
  for (const BoardImage& b : images) {
    if (b.image.width != images.front().image.width || b.image.height != images.front().image.height)
      return invalid(b.name, "image is " + std::to_string(b.image.width) + "x" + std::to_string(b.image.height) +
                                 ", " + images.front().name + " is " + std::to_string(images.front().image.width) +
                                 "x" + std::to_string(images.front().image.height) + ": images of different cameras");
    PMD_TRY_ASSIGN(BoardCorners c, detect_charuco(b, board));
    views.push_back(std::move(c));
  }
  return calibrate_camera_from_corners(views, images.front().image.width, images.front().image.height, o);
}

Status run_camera(const CameraArgs& a) {
  if (a.board.empty() == a.charuco.empty()) return invalid("--board", "give one of --board (a checkerboard) and --charuco");
  if (!a.board.empty() && a.marker_mm != 0) return invalid("--marker-mm", "is for a ChArUco board (--charuco), not --board");
  std::optional<CheckerboardSpec> checker;
  std::optional<CharucoSpec> charuco;
  if (!a.board.empty()) {
    PMD_TRY_ASSIGN(checker, parse_board(a.board, a.square_mm));
  } else {
    PMD_TRY_ASSIGN(charuco, parse_charuco(a));
  }
  std::vector<BoardImage> images;
  for (const std::string& f : a.images) {
    PMD_TRY_ASSIGN(Image<std::uint16_t> img, read_frame_png(f));
    images.push_back({f, std::move(img), 16});
  }
  CameraCalibrationOptions o;
  o.fix_k3 = a.fix_k3;
  o.square_pixels = a.square_pixels;
  o.min_images = a.min_images;
  CameraCalibration cal;
  BoardRecord board;
  if (checker) {
    PMD_TRY_ASSIGN(cal, calibrate_camera(images, *checker, o));
    board.cols = checker->cols;
    board.rows = checker->rows;
    board.square_mm = checker->square_mm;
  } else {
    PMD_TRY_ASSIGN(cal, calibrate_charuco(images, *charuco, o));
    board = {"charuco", 0, 0, charuco->squares_x, charuco->squares_y, charuco->square_mm, charuco->marker_mm, charuco->dictionary};
  }
  CameraFile cf = camera_file_of(cal, board, o);
  for (const std::string& f : a.images) {
    PMD_TRY_ASSIGN(std::string h, sha256_file(f));
    cf.sources.push_back({"board_image", f, h});
  }
  cf.created = iso8601_utc(std::chrono::system_clock::now());
  for (const std::string& w : cal.warnings) std::fprintf(stderr, "pmd-lab: warning: %s\n", w.c_str());
  PMD_TRY(write_camera_file(a.out, cf));
  const auto& K = cal.camera.K;
  std::printf("camera %dx%d: fx %.2f +- %.2f  fy %.2f +- %.2f  cx %.2f +- %.2f  cy %.2f +- %.2f px\n",
              cal.camera.width, cal.camera.height, K(0, 0), cal.std.fx, K(1, 1), cal.std.fy, K(0, 2), cal.std.cx,
              K(1, 2), cal.std.cy);
  std::printf("dist k1 %.5f k2 %.5f p1 %.6f p2 %.6f k3 %.5f; RMS reprojection %.3f px; %zu of %zu images detected\n",
              cal.camera.dist[0], cal.camera.dist[1], cal.camera.dist[2], cal.camera.dist[3], cal.camera.dist[4],
              cal.rms_px, images.size() - cal.undetected().size(), images.size());
  std::printf("wrote %s\n", a.out.c_str());
  return Status::Ok();
}

// ---------------------------------------------------------------- screen

struct ScreenArgs {
  std::string camera, out, pictures, stage, fiducials, method = "inverse-ray";
  std::vector<std::string> poses;
  double flat_thickness_mm = 0, flat_diameter_mm = 300;
  bool flat_no_notch = false, no_sag = false, joint = false;
  int stride = 2, sag_degree = 6, threads = 1;  // stride: docs/calibration.md (accuracy against time)
  double min_modulation = 0.02;
};


// --fiducials FILE: marks on the stage with their stage coordinates (from
// the recipe or the stage drawing) and where the camera sees them:
//   {"fiducials": [{"name": "F1", "world_xy_mm": [-165, -60], "world_z_mm": 0,
//                   "pixel": [312.4, 1050.2]}, ...]}
// Errors name the file and the key path, e.g. FILE: fiducials[1].pixel.
Expected<std::vector<Fiducial>> read_fiducials(const std::string& file) {
  PMD_TRY_ASSIGN(const nlohmann::json j, jf::read_json_file(file));
  auto in_file = [&file](Error e) {
    e.field = file + ": " + e.field;
    return e;
  };
  if (!j.is_object()) return Error{ErrorCode::kFormat, file, "must be a JSON object with a \"fiducials\" array"};
  auto list = jf::member(j, "fiducials", "");
  if (!list.ok()) return in_file(list.error());
  if (!(*list)->is_array()) return Error{ErrorCode::kFormat, file + ": fiducials", "must be an array"};
  std::vector<Fiducial> out;
  for (std::size_t i = 0; i < (*list)->size(); ++i) {
    const nlohmann::json& f = (**list)[i];
    const std::string path = jf::index("fiducials", i);
    if (!f.is_object()) return Error{ErrorCode::kFormat, file + ": " + path, "must be an object"};
    Fiducial fd;
    auto name = jf::string(f, "name", path);
    if (!name.ok()) return in_file(name.error());
    auto xy = jf::numbers(f, "world_xy_mm", path, 2);
    if (!xy.ok()) return in_file(xy.error());
    auto z = jf::number_or(f, "world_z_mm", path, 0.0);
    if (!z.ok()) return in_file(z.error());
    auto px = jf::numbers(f, "pixel", path, 2);
    if (!px.ok()) return in_file(px.error());
    fd.name = *name;
    fd.world_xy_mm = Eigen::Vector2d((*xy)[0], (*xy)[1]);
    fd.world_z_mm = *z;
    fd.pixel = Eigen::Vector2d((*px)[0], (*px)[1]);
    out.push_back(fd);
  }
  // One mark fixes neither centre nor orientation; without this the stage
  // would quietly fall back to the notch.
  if (out.size() < 2)
    return Error{ErrorCode::kInvalidArgument, file + ": fiducials", "needs at least 2 marks (centre and orientation)"};
  return out;
}

Status write_pictures(const fs::path& dir, const ScreenCalibration& cal, const std::vector<PoseObservations>& poses,
                      int stride) {
  const CameraModel& cam = cal.camera;
  const auto flat_res = inverse_ray_residuals(cam, cal.screen_flat, cal.mirrors_flat, poses);
  HeatmapOptions o;
  o.unit = "um";
  o.robust_percent = 0.5;
  o.colormap = Colormap::kTurbo;
  o.vmin = 0.0;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    char name[64];
    std::snprintf(name, sizeof name, "pose_%02zu_residual.png", k);
    o.title = "pose " + std::to_string(k) + " (" + poses[k].name + "): |residual| in the screen plane, final";
    PMD_TRY(write_image_heatmap_png(residual_image(poses[k], cal.bundle.residual_mm[k], cam.width, cam.height, stride),
                                    o, (dir / name).string()));
    std::snprintf(name, sizeof name, "pose_%02zu_residual_without_sag.png", k);
    o.title = "pose " + std::to_string(k) + ": |residual| of the first adjustment (no sag term)";
    PMD_TRY(write_image_heatmap_png(residual_image(poses[k], flat_res[k], cam.width, cam.height, stride), o,
                                    (dir / name).string()));
  }
  o.x_label = "screen u / 32 px";
  o.y_label = "screen v / 32 px";
  o.title = "all poses: |mean residual| per 32 px of the panel, final";
  PMD_TRY(write_image_heatmap_png(screen_residual_image(poses, cal.bundle.residual_mm, cal.screen, 32), o,
                                  (dir / "screen_residual.png").string()));
  o.title = "all poses: |mean residual| per 32 px of the panel, without the sag term";
  PMD_TRY(write_image_heatmap_png(screen_residual_image(poses, flat_res, cal.screen_flat, 32), o,
                                  (dir / "screen_residual_without_sag.png").string()));
  if (cal.screen.sag) {
    const SagGrid& g = *cal.screen.sag;
    Image<float> img(g.nx, g.ny);
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) img(i, j) = static_cast<float>(g.z_mm[static_cast<std::size_t>(j * g.nx + i)]);
    HeatmapOptions s;
    s.title = "screen sag (eq. 6) along +z of the screen";
    s.unit = "mm";
    s.colormap = Colormap::kDiverging;
    s.symmetric = true;
    s.x_label = "node i: u = " + fmt(g.u0, 4) + " + " + fmt(g.du, 3) + " i (screen px)";
    s.y_label = "node j: v = " + fmt(g.v0, 4) + " + " + fmt(g.dv, 3) + " j";
    PMD_TRY(write_image_heatmap_png(img, s, (dir / "sag.png").string()));
  }
  return Status::Ok();
}

Status run_screen(const ScreenArgs& a) {
  const auto t0 = std::chrono::steady_clock::now();
  if (a.poses.empty()) return invalid("--pose", "give the mirror-pose datasets, at least 3");
  if (a.method != "inverse-ray" && a.method != "reprojection-2d")
    return invalid("--method", "must be inverse-ray (default) or reprojection-2d");
  std::vector<Fiducial> fiducials;  // read before the slow part: a bad file fails at once
  if (!a.fiducials.empty()) {
    if (a.stage.empty()) return invalid("--fiducials", "needs --stage (the dataset of the reference flat on the pins)");
    PMD_TRY_ASSIGN(fiducials, read_fiducials(a.fiducials));
  }
  PMD_TRY_ASSIGN(CameraFile camfile, read_camera_file(a.camera));
  const CameraModel& cam = camfile.camera;
  std::optional<CameraCalibration> board;  // --joint: checked before the slow part
  if (a.joint) {
    if (a.method != "inverse-ray") return invalid("--joint", "refines the inverse-ray adjustment; not with --method " + a.method);
    PMD_TRY_ASSIGN(board, camera_calibration_from_file(camfile, a.camera));
  }

  // Decode every pose; check that they belong together.
  PMD_TRY_ASSIGN(ObservedPoses observed, observe_poses(a.poses, cam, a.stride, a.min_modulation, [](const ScreenFitPose& p) {
                   for (const std::string& w : p.warnings) std::fprintf(stderr, "pmd-lab: warning: %s: %s\n", p.name.c_str(), w.c_str());
                   std::printf("%s: %zu of %zu pixels decoded, %zu correspondences\n", p.name.c_str(), p.valid, p.pixels, p.correspondences);
                 }));
  const std::vector<PoseObservations>& poses = observed.observations;
  const Dataset& ref = observed.reference;
  ScreenModel panel = ref.screen;
  panel.sag.reset();
  ScreenCalibrationOptions so;
  so.fit_sag = !a.no_sag;
  so.sag.degree = a.sag_degree;
  so.bundle.num_threads = a.threads;
  if (a.method == "reprojection-2d") {
    so.bundle.cost = BundleCost::kReprojection2D;
    so.fit_sag = false;
  }
  std::optional<JointCalibration> joint;
  ScreenCalibration cal;
  if (board) {
    // The board corners and the mirror data in one adjustment
    // (docs/calibration.md "Joint refinement"); parameters the camera fit
    // held (camera.json "fit") stay held.
    JointOptions jo;
    if (camfile.fit) {
      jo.fix_k3 = camfile.fit->fix_k3;
      jo.fix_tangential = camfile.fit->fix_tangential;
      jo.square_pixels = camfile.fit->square_pixels;
    } else {  // a camera.json without "fit": what its zero 1-sigma says was held
      jo.fix_k3 = camfile.std.dist[4] == 0 && cam.dist[4] == 0;
      jo.fix_tangential = camfile.std.dist[2] == 0 && camfile.std.dist[3] == 0 && cam.dist[2] == 0 && cam.dist[3] == 0;
    }
    jo.num_threads = a.threads;
    JointCalibration j;
    PMD_TRY_ASSIGN(cal, calibrate_screen_jointly(*board, panel, poses, so, jo, &j));
    const auto& K0 = cam.K;
    const auto& K1 = j.camera.K;
    std::printf("joint refinement of %zu board views and %zu poses: fx %+.3f, fy %+.3f, cx %+.3f, cy %+.3f px; board RMS "
                "%.4f px; sigma0 %.3f; %d iterations\n",
                j.board_poses.size(), poses.size(), K1(0, 0) - K0(0, 0), K1(1, 1) - K0(1, 1), K1(0, 2) - K0(0, 2),
                K1(1, 2) - K0(1, 2), j.board_rms_px, j.uncertainty.sigma0, j.summary.iterations);
    joint = std::move(j);
  } else {
    PMD_TRY_ASSIGN(cal, calibrate_screen(cam, panel, poses, so));
  }

  std::optional<StageCalibration> stage;
  if (!a.stage.empty()) {
    PMD_TRY_ASSIGN(DecodedPose dd, decode_pose_dataset(a.stage, a.min_modulation));
    PMD_TRY(same_pose_settings(ref, a.poses.front(), dd.dataset, a.stage, cam));
    StageObservation so2 = stage_observation(a.stage, dd.decoded, a.flat_thickness_mm);
    so2.diameter_mm = a.flat_diameter_mm;
    so2.notch = !a.flat_no_notch;
    so2.fiducials = fiducials;
    StageOptions sto;
    sto.observations.stride_px = a.stride;
    sto.bundle.num_threads = a.threads;
    PMD_TRY_ASSIGN(stage, calibrate_stage(cal.camera, cal.screen, so2, sto));
  }

  // The calibration file.
  CalibrationRun run;
  run.camera = camfile;
  run.camera_path = a.camera;
  run.pose_paths = a.poses;
  run.stage_path = a.stage;
  run.flat_thickness_mm = a.flat_thickness_mm;
  run.fiducials_path = a.fiducials;
  run.options = so;
  run.stride_px = a.stride;
  run.software = "pmd-lab " + std::string(pmd::version());
  run.joint = joint;
  PMD_TRY_ASSIGN(const CalibrationFile cf, assemble_calibration(run, cal, stage));
  for (const std::string& w : cf.warnings) std::fprintf(stderr, "pmd-lab: warning: %s\n", w.c_str());

  // Pictures first, the calibration last: a calibration file on disk means
  // everything succeeded.
  const fs::path pics =
      a.pictures.empty() ? fs::path(fs::path(a.out).replace_extension("").string() + "-residuals") : fs::path(a.pictures);
  PMD_TRY(write_directory_atomic(pics, [&](const fs::path& tmp) { return write_pictures(tmp, cal, poses, a.stride); }));
  PMD_TRY(write_calibration_file(a.out, cf));

  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const Eigen::Vector3d& ts = cf.screen_translation_std_mm;
  const Eigen::Vector3d& rs = cf.screen_rotation_std_deg;
  std::printf("screen t_sc (%.3f, %.3f, %.3f) mm +- (%.4f, %.4f, %.4f); rotation +- (%.5f, %.5f, %.5f) deg\n",
              cal.screen.t_sc.x(), cal.screen.t_sc.y(), cal.screen.t_sc.z(), ts.x(), ts.y(), ts.z(), rs.x(), rs.y(), rs.z());
  for (std::size_t k = 0; k < poses.size(); ++k)
    std::printf("  %s: residual RMS %.4f mm = %.3f screen px (without sag %.4f mm); normal +- %.5f deg\n",
                a.poses[k].c_str(), cal.bundle.residuals[k].rms_mm, cal.bundle.residuals[k].rms_px,
                cal.residuals_flat[k].rms_mm, cal.bundle.uncertainty.mirror_normal_deg[k]);
  if (cal.screen.sag) std::printf("screen sag PV %.3f mm\n", cf.sag_pv_mm);
  if (stage)
    std::printf("stage: origin %.3f mm from the camera, z tilt %.4f deg from the camera axis, centre +- %.3f mm (%s)\n",
                stage->t_wc.norm(), std::acos(std::clamp(-stage->R_wc(2, 2), -1.0, 1.0)) * kRad2Deg,
                stage->centre_std_mm, stage->orientation.c_str());
  std::printf("calibration %.1f s (adjustment %.1f s); wrote %s and pictures in %s\n", total, cal.time_s, a.out.c_str(),
              pics.c_str());
  return Status::Ok();
}

}  // namespace

void add_calibrate(CLI::App& app, Command* run_out) {
  CLI::App* sub = app.add_subcommand("calibrate", "system calibration: camera intrinsics, screen pose and sag, stage");
  sub->require_subcommand(1);

  auto ca = std::make_shared<CameraArgs>();
  CLI::App* cam =
      sub->add_subcommand("camera", "camera intrinsics from checkerboard or ChArUco images (section 3, step 1)");
  CLI::Option* checker =
      cam->add_option("--board", ca->board, "a checkerboard of COLSxROWS inner corners, e.g. 9x6 for 10x7 squares");
  CLI::Option* charuco = cam->add_option(
      "--charuco", ca->charuco, "a ChArUco board of COLSxROWS squares, e.g. 12x9 (partial views count)");
  checker->excludes(charuco);
  cam->add_option("--square-mm", ca->square_mm, "square size, mm")->required()->check(CLI::PositiveNumber);
  cam->add_option("--marker-mm", ca->marker_mm, "ChArUco marker size, mm")->check(CLI::PositiveNumber);
  cam->add_option("--dictionary", ca->dictionary, "ChArUco dictionary, OpenCV's predefined: 4x4_50 ... 7x7_1000 (default 5x5_100)");
  cam->add_option("--out", ca->out, "camera.json to write")->required();
  cam->add_option("IMAGE", ca->images, "grayscale board images (PNG)")->required();
  cam->add_flag("--fix-k3", ca->fix_k3, "hold k3 at 0 (few views of a narrow lens)");
  cam->add_flag("--square-pixels", ca->square_pixels, "fx = fy (a sensor with square pixels)");
  cam->add_option("--min-images", ca->min_images, "fewest detected images accepted")->check(CLI::Range(1, 1000));
  cam->callback([ca, run_out] { *run_out = [ca] { return run_camera(*ca); }; });

  auto sa = std::make_shared<ScreenArgs>();
  CLI::App* scr = sub->add_subcommand("screen", "screen pose, mirror planes and screen sag from mirror poses (steps 2-3)");
  scr->add_option("--camera", sa->camera, "camera.json from calibrate camera")->required();
  scr->add_option("--pose", sa->poses, "a mirror-pose dataset (repeat, at least 3)")->required();
  scr->add_option("--out", sa->out, "calibration.json to write")->required();
  scr->add_option("--stage", sa->stage, "dataset of the reference flat on the support pins (measures the stage frame)");
  scr->add_option("--flat-thickness-mm", sa->flat_thickness_mm, "reflecting face of the flat above the pins")
      ->check(CLI::NonNegativeNumber);
  scr->add_option("--flat-diameter-mm", sa->flat_diameter_mm, "nominal diameter of the flat")->check(CLI::PositiveNumber);
  scr->add_flag("--flat-no-notch", sa->flat_no_notch, "the flat has no notch (then the orientation is not measurable)");
  scr->add_option("--fiducials", sa->fiducials,
                  "JSON of stage marks (name, world_xy_mm, pixel): centre and orientation from them, needs --stage");
  scr->add_flag("--no-sag", sa->no_sag, "do not fit the screen sag (eq. 6)");
  scr->add_flag("--joint", sa->joint,
                "then refine the camera intrinsics, board poses, screen and mirrors together (needs camera.json's views)");
  scr->add_option("--sag-degree", sa->sag_degree, "polynomial degree of the sag surface")->check(CLI::Range(2, 10));
  scr->add_option("--stride", sa->stride, "use every N-th camera pixel along x and y (default 2; 8: a quick look)")->check(CLI::Range(1, 64));
  scr->add_option("--method", sa->method, "inverse-ray (default, the paper) or reprojection-2d (comparison only)");
  scr->add_option("--pictures", sa->pictures, "directory for the residual pictures (default: OUT without .json + -residuals)");
  scr->add_option("--threads", sa->threads, "solver threads")->check(CLI::Range(1, 64));
  scr->add_option("--min-modulation", sa->min_modulation, "decode: minimum fringe modulation, fraction of full scale")
      ->check(CLI::Range(0.0, 1.0));
  scr->callback([sa, run_out] { *run_out = [sa] { return run_screen(*sa); }; });

  add_calibrate_verify(sub, run_out);
}

}  // namespace pmd::lab
