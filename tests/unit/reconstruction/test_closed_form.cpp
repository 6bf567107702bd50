// The screen point a camera pixel sees on a tilted flat mirror, in closed
// form (plane reflection, plane-plane intersection, rays from OpenCV's
// undistortPoints): an outside check on both the simulator's tracer and the
// reconstruction's slope geometry, which share the camera and screen code.
#include <cmath>
#include <cstdio>
#include <memory>

#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "metrology/reconstruction/rc.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

namespace pmd {
namespace {

struct Flat {
  double z0, a, b;  // z = z0 + a x + b y
};

// Screen coordinates seen by camera pixel px off the flat, or NaN.
Eigen::Vector2d closed_form_uv(const sim::Scene& s, const Flat& f, const cv::Point2d& xn) {
  const CameraModel& c = s.camera;
  const Eigen::Matrix3d R_cw = c.R_wc.transpose();
  const Eigen::Vector3d C = -R_cw * c.t_wc;
  const Eigen::Vector3d d = (R_cw * Eigen::Vector3d(xn.x, xn.y, 1.0)).normalized();
  // Ray C + t d meets z = z0 + a x + b y.
  const double t = (f.z0 + f.a * C.x() + f.b * C.y() - C.z()) / (d.z() - f.a * d.x() - f.b * d.y());
  const Eigen::Vector3d X = C + t * d;
  const Eigen::Vector3d n = Eigen::Vector3d(-f.a, -f.b, 1.0).normalized();
  const Eigen::Vector3d r = d - 2.0 * d.dot(n) * n;
  // The screen plane in the world: X_w = R_cw (R_sc X_s + t_sc - t_wc).
  const Eigen::Vector3d S0 = R_cw * (s.screen.t_sc - c.t_wc);
  const Eigen::Vector3d eu = R_cw * s.screen.R_sc.col(0), ev = R_cw * s.screen.R_sc.col(1);
  const Eigen::Vector3d en = R_cw * s.screen.R_sc.col(2);
  const double k = (S0 - X).dot(en) / r.dot(en);
  if (!(k > 0)) return {NAN, NAN};
  const Eigen::Vector3d P = X + k * r;
  return {(P - S0).dot(eu) / s.screen.pitch_u_mm, (P - S0).dot(ev) / s.screen.pitch_v_mm};
}

cv::Mat cv_K(const CameraModel& c) {
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) K.at<double>(r, k) = c.K(r, k);
  return K;
}

struct ClosedForm {
  sim::Scene scene;
  Flat flat{0.3, 1.5e-3, -2.5e-3};
  Image<float> u, v;  // closed-form screen coordinates where the wafer is seen
  sim::TruthMaps traced;
};

const ClosedForm& closed_form() {
  static const ClosedForm cf = [] {
    ClosedForm out;
    out.scene = sim::default_scene(100.0);
    out.scene.surface = std::make_shared<sim::Plane>(out.flat.z0, out.flat.a, out.flat.b);
    out.traced = sim::trace_all(out.scene);
    const CameraModel& c = out.scene.camera;
    std::vector<cv::Point2d> px, xn;
    for (int y = 0; y < c.height; ++y)
      for (int x = 0; x < c.width; ++x) px.emplace_back(x, y);
    const cv::Mat dist = (cv::Mat_<double>(1, 5) << c.dist[0], c.dist[1], c.dist[2], c.dist[3], c.dist[4]);
    cv::undistortPoints(px, xn, cv_K(c), dist, cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-15));
    out.u = Image<float>(c.width, c.height, NAN);
    out.v = Image<float>(c.width, c.height, NAN);
    for (int y = 0; y < c.height; ++y)
      for (int x = 0; x < c.width; ++x) {
        // Only where the tracer says the pixel sees the wafer and the panel:
        // the outline is the simulator's business, the geometry is not.
        if (!std::isfinite(out.traced.u(x, y))) continue;
        const Eigen::Vector2d uv = closed_form_uv(out.scene, out.flat, xn[static_cast<std::size_t>(y) * c.width + x]);
        out.u(x, y) = static_cast<float>(uv.x());
        out.v(x, y) = static_cast<float>(uv.y());
      }
    return out;
  }();
  return cf;
}

TEST(ClosedForm, TracerAgreesWithTheReflectionOffATiltedFlat) {
  const ClosedForm& cf = closed_form();
  double worst = 0;
  std::size_t n = 0;
  for (std::size_t p = 0; p < cf.u.size(); ++p) {
    if (!std::isfinite(cf.traced.u.data[p])) continue;
    worst = std::max({worst, static_cast<double>(std::abs(cf.traced.u.data[p] - cf.u.data[p])),
                      static_cast<double>(std::abs(cf.traced.v.data[p] - cf.v.data[p]))});
    ++n;
  }
  std::printf("tracer vs closed form: worst %.2e screen px over %zu pixels\n", worst, n);
  EXPECT_GT(n, 100000u);
  // Both stored as float32 (~2e-4 px at 4000 px); 1e-3 px is 20x below the
  // 0.02 px decode noise.
  EXPECT_LT(worst, 1e-3) << "over " << n << " pixels";
}

TEST(ClosedForm, RcSlopesFromClosedFormScreenPointsAreThePlaneSlopes) {
  const ClosedForm& cf = closed_form();
  const Grid g = Grid::centered(100.0, 1.0);
  Map z(g);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) z(i, j) = cf.flat.z0 + cf.flat.a * g.x(i) + cf.flat.b * g.y(j);
  Map sx, sy;
  rc_slopes({&cf.u, &cf.v}, cf.scene.camera, cf.scene.screen, z, &sx, &sy);
  double worst = 0;
  int n = 0;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      if (std::hypot(g.x(i), g.y(j)) > 45.0) continue;
      ASSERT_TRUE(sx.valid(i, j) && sy.valid(i, j));
      worst = std::max({worst, std::abs(sx(i, j) - cf.flat.a), std::abs(sy(i, j) - cf.flat.b)});
      ++n;
    }
  std::printf("RC slopes from closed-form screen points: worst slope error %.2e rad over %d nodes\n", worst, n);
  EXPECT_GT(n, 6000);
  // As in test_rc.cpp: 1 urad is 0.004 screen px, below the decode noise.
  EXPECT_LT(worst, 1e-6);
}

}  // namespace
}  // namespace pmd
