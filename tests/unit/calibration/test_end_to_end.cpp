// End to end through the optical forward model: rendered fringe frames of
// a flat mirror in three poses and of a notched reference flat on the
// pins (sim::render, 1920x1200, 12 bit, lens blur, read noise), decoded
// (fringe::decode), then the whole calibration: closed form, inverse
// ray-trace adjustment, sag model selection, stage frame.
#include <chrono>
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "calib_sim.hpp"
#include "metrology/calibration/screen_calibration.hpp"
#include "metrology/calibration/stage.hpp"
#include "metrology/fringe/decode.hpp"
#include "sim/render.hpp"

namespace pmd {
namespace {
using namespace calibtest;

sim::Scene noisy(sim::Scene s, std::uint64_t seed) {
  s.render.read_noise_fs = 0.002;
  s.render.seed = seed;
  return s;
}

// The notched reference flat: 300 mm, its face 10 mm above the pins.
constexpr double kFlatThicknessMm = 10.0;
sim::Scene flat_scene(const sim::Scene& rig) {
  sim::Scene s = rig;
  s.surface = std::make_shared<sim::Plane>(kFlatThicknessMm, 0.0, 0.0);
  s.wafer.diameter_mm = 300.0;
  s.wafer.notch = true;
  return noisy(s, 77);
}

const DecodeResult& flat_decode() {
  static const DecodeResult d = render_and_decode(flat_scene(sim::default_scene()));
  return d;
}

void expect_stage(const StageCalibration& st, const CameraModel& truth, const char* what, double max_origin_mm,
                  double max_z_deg, double max_xy_deg) {
  const Eigen::Vector3d origin_err_w = truth.R_wc.transpose() * (st.t_wc - truth.t_wc);
  const double z_deg = normal_error_deg(st.R_wc.col(2), truth.R_wc.col(2));
  const double x_deg = normal_error_deg(st.R_wc.col(0), truth.R_wc.col(0));
  std::printf("%s: origin error (%.4f, %.4f, %.4f) mm in the stage frame; z axis %.5f deg, x axis %.4f deg; "
              "reported centre 1-sigma %.4f mm, orientation 1-sigma %.4f deg; edge diameter %.3f mm (RMS %.3f mm)\n",
              what, origin_err_w.x(), origin_err_w.y(), origin_err_w.z(), z_deg, x_deg, st.centre_std_mm,
              st.orientation_std_deg, st.edge_diameter_mm, st.edge_rms_mm);
  EXPECT_LT(origin_err_w.norm(), max_origin_mm) << what;
  EXPECT_LT(z_deg, max_z_deg) << what;
  EXPECT_LT(x_deg, max_xy_deg) << what;
}

TEST(EndToEnd, RenderedPosesDecodeAndCalibrate) {
  const sim::Scene rig = sim::default_scene();
  const auto specs = twelve_poses();
  std::vector<PoseObservations> poses;
  std::vector<MirrorPlane> truth;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < 3; ++k) {
    const sim::Scene s = noisy(mirror_scene(rig, specs[static_cast<std::size_t>(k)]), 10 + static_cast<std::uint64_t>(k));
    const DecodeResult d = render_and_decode(s);
    ObservationOptions oo;
    oo.stride_px = 8;
    auto o = observations_from_decode(d, "pose" + std::to_string(k), 3840, 2160, oo);
    ASSERT_TRUE(o.ok()) << o.error().message();
    // The decode's own phase noise, against the traced truth.
    const sim::Tracer tracer(s);
    double ss = 0;
    int n = 0;
    for (std::size_t i = 0; i < o->size(); i += 7) {
      const auto t = tracer.trace(o->pixel[i]);
      if (!t || !t->on_panel) continue;
      ss += (o->uv[i] - t->uv).squaredNorm();
      ++n;
    }
    std::printf("pose %d: %zu correspondences, decoded minus traced RMS %.4f screen px\n", k, o->size(),
                std::sqrt(ss / std::max(n, 1)));
    poses.push_back(std::move(*o));
    truth.push_back(true_mirror(s));
  }
  const double render_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  auto r = calibrate_screen(rig.camera, rig.screen, poses);
  ASSERT_TRUE(r.ok()) << r.error().message();
  const double t_err = (r->screen.t_sc - rig.screen.t_sc).norm();
  const double rot_err = rotation_error_deg(r->screen.R_sc, rig.screen.R_sc);
  double n_err = 0;
  for (std::size_t k = 0; k < truth.size(); ++k)
    n_err = std::max(n_err, normal_error_deg(r->mirrors[k].normal_c, truth[k].normal_c));
  std::printf("rendered + decoded, 3 poses: screen t %.4f mm, rotation %.5f deg, normals %.5f deg; residual RMS %.4f "
              "screen px; sag degree %d; render+decode %.1f s, calibration %.2f s\n",
              t_err, rot_err, n_err, r->bundle.residuals[0].rms_px, r->sag_degree, render_s, r->time_s);
  EXPECT_LE(t_err, 0.05);
  EXPECT_LE(rot_err, 0.005);
  EXPECT_LE(n_err, 0.005);
  EXPECT_EQ(r->camera.K, rig.camera.K);

  // The stage frame from the flat, with the calibrated screen.
  StageObservation flat = stage_observation("flat", flat_decode(), kFlatThicknessMm);
  auto st = calibrate_stage(r->camera, r->screen, flat);
  ASSERT_TRUE(st.ok()) << st.error().message();
  EXPECT_EQ(st->orientation, "notch");
  expect_stage(*st, rig.camera, "stage from the notched flat (calibrated screen)", 0.05, 0.005, 0.15);
}

// Fiducials with known stage coordinates fix centre and orientation
// instead of the notch; the edge centre remains as a cross-check.
TEST(EndToEnd, StageFromFiducials) {
  const sim::Scene rig = sim::default_scene();
  StageObservation flat = stage_observation("flat", flat_decode(), kFlatThicknessMm);
  // Marks on the stage outside the flat, seen with 0.1 px detection errors.
  const std::vector<Eigen::Vector2d> jitter{{0.1, -0.05}, {-0.08, 0.1}, {0.03, 0.09}};
  int i = 0;
  for (const auto& [name, xy] : std::vector<std::pair<std::string, Eigen::Vector2d>>{
           {"F1", {-165, -60}}, {"F2", {165, -60}}, {"F3", {0, 170}}}) {
    Fiducial f;
    f.name = name;
    f.world_xy_mm = xy;
    f.pixel = project_world(rig.camera, Eigen::Vector3d(xy.x(), xy.y(), 0.0)) + jitter[static_cast<std::size_t>(i++)];
    flat.fiducials.push_back(f);
  }
  auto st = calibrate_stage(rig.camera, rig.screen, flat);
  ASSERT_TRUE(st.ok()) << st.error().message();
  EXPECT_EQ(st->orientation, "fiducials");
  std::printf("fiducials: RMS %.4f mm, fiducial vs edge centre %.4f mm\n", st->fiducial_rms_mm, st->fiducial_vs_edge_mm);
  expect_stage(*st, rig.camera, "stage from fiducials", 0.05, 0.005, 0.02);
  EXPECT_LT(st->fiducial_vs_edge_mm, 0.1);

  // Without notch and fiducials the orientation is not measurable: refused.
  StageObservation bare = flat;
  bare.fiducials.clear();
  bare.notch = false;
  auto e = calibrate_stage(rig.camera, rig.screen, bare);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().field, "flat");
}

}  // namespace
}  // namespace pmd
