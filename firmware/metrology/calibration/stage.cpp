#include "metrology/calibration/stage.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <utility>

#include <Eigen/Dense>

#include "metrology/calibration/closed_form.hpp"
#include "metrology/calibration/rotation.hpp"

namespace pmd {

using calibration_detail::kRad2Deg;

namespace {

struct Circle {
  Eigen::Vector2d c{0, 0};
  double r = 0;
};

// Algebraic (Kasa) start, then Gauss-Newton on the geometric distance.
std::optional<Circle> fit_circle(const std::vector<Eigen::Vector2d>& p, const std::vector<char>& keep) {
  Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  std::size_t n = 0;
  Eigen::Vector2d mean(0, 0);
  for (std::size_t i = 0; i < p.size(); ++i)
    if (keep[i]) {
      mean += p[i];
      ++n;
    }
  if (n < 5) return std::nullopt;
  mean /= static_cast<double>(n);
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (!keep[i]) continue;
    const Eigen::Vector2d q = p[i] - mean;
    const Eigen::Vector3d a(q.x(), q.y(), 1.0);
    N += a * a.transpose();
    rhs += a * (-q.squaredNorm());
  }
  const Eigen::Vector3d s = N.ldlt().solve(rhs);
  Circle c;
  c.c = Eigen::Vector2d(-0.5 * s(0), -0.5 * s(1));
  c.r = std::sqrt(std::max(0.0, c.c.squaredNorm() - s(2)));
  for (int it = 0; it < 20; ++it) {
    Eigen::Matrix3d JtJ = Eigen::Matrix3d::Zero();
    Eigen::Vector3d Jtr = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < p.size(); ++i) {
      if (!keep[i]) continue;
      const Eigen::Vector2d q = p[i] - mean - c.c;
      const double len = q.norm();
      if (len < 1e-9) continue;
      const Eigen::Vector3d J(-q.x() / len, -q.y() / len, -1.0);
      JtJ += J * J.transpose();
      Jtr += J * (len - c.r);
    }
    const Eigen::Vector3d step = JtJ.ldlt().solve(-Jtr);
    c.c += step.head<2>();
    c.r += step(2);
    if (step.norm() < 1e-10) break;
  }
  c.c += mean;
  if (!std::isfinite(c.r) || !c.c.allFinite()) return std::nullopt;
  return c;
}

}  // namespace

StageObservation stage_observation(std::string name, const DecodeResult& decoded, double thickness_mm) {
  StageObservation o;
  o.name = std::move(name);
  o.u = decoded.u;
  o.v = decoded.v;
  o.modulation = decoded.modulation;
  o.thickness_mm = thickness_mm;
  return o;
}

Expected<StageCalibration> calibrate_stage(const CameraModel& camera, const ScreenModel& screen,
                                           const StageObservation& flat, const StageOptions& o) {
  const std::string& nm = flat.name;
  if (flat.u.width != camera.width || flat.u.height != camera.height || flat.v.width != camera.width ||
      flat.v.height != camera.height)
    return invalid(nm, "decoded maps do not match the camera size");
  if (!(flat.thickness_mm >= 0)) return invalid("flat_thickness_mm", "must be >= 0");
  PMD_TRY_ASSIGN(PoseObservations obs,
                 observations_from_maps(flat.u, flat.v, nm, screen.width_px, screen.height_px, o.observations));

  // The flat's plane: start from its virtual screen (the screen is known, so
  // one pose determines the mirror), refine with the screen held fixed.
  PMD_TRY_ASSIGN(VirtualScreenEstimate vse, estimate_virtual_screen(camera, screen, obs));
  const Eigen::Matrix3d H = vse.pose.R_vc * screen.R_sc.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(0.5 * (H + H.transpose()));
  MirrorPlane m0;
  m0.normal_c = es.eigenvectors().col(0);  // eigenvalue -1
  m0.distance_mm = 0.5 * m0.normal_c.dot(householder(m0.normal_c) * screen.t_sc - vse.pose.t_vc);
  if (m0.distance_mm < 0) {
    m0.normal_c = -m0.normal_c;
    m0.distance_mm = -m0.distance_mm;
  }
  BundleOptions bo = o.bundle;
  bo.cost = BundleCost::kInverseRay;
  bo.fix_screen = true;
  const std::vector<MirrorPlane> start{m0};
  const std::vector<PoseObservations> pv{obs};
  PMD_TRY_ASSIGN(BundleResult ba, bundle_adjust(camera, screen, start, pv, bo));
  if (ba.summary.under_determined) return Error{ErrorCode::kDegenerate, nm, ba.summary.message};
  StageCalibration out;
  out.flat = ba.mirrors[0];
  out.flat_residuals = ba.residuals[0];
  out.flat_normal_std_deg = ba.uncertainty.mirror_normal_deg[0];
  out.flat_distance_std_mm = ba.uncertainty.mirror_distance_mm[0];
  const Eigen::Vector3d n = out.flat.normal_c;
  const double d = out.flat.distance_mm;

  // In-plane basis (any), and the edge of the flat.
  const Eigen::Vector3d h = std::abs(n.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  const Eigen::Vector3d a1 = (h - h.dot(n) * n).normalized(), a2 = n.cross(a1);
  auto on_plane = [&](const Eigen::Vector2d& px, double height) -> std::optional<Eigen::Vector3d> {
    const Eigen::Vector3d r = pixel_ray_camera(camera, px);
    const double nr = n.dot(r);
    if (!(nr < 0)) return std::nullopt;
    return ((height - d) / nr) * r;  // n.X + d = height
  };
  auto valid = [&](int x, int y) {
    return x >= 0 && y >= 0 && x < flat.u.width && y < flat.u.height && std::isfinite(flat.u(x, y)) &&
           std::isfinite(flat.v(x, y));
  };
  const bool have_mod = flat.modulation.width == flat.u.width && flat.modulation.height == flat.u.height;
  auto mod_at = [&](double x, double y) {
    if (!(x >= 0 && y >= 0 && x <= flat.u.width - 1 && y <= flat.u.height - 1)) return std::nan("");
    const int x0 = std::min(static_cast<int>(x), flat.u.width - 2), y0 = std::min(static_cast<int>(y), flat.u.height - 2);
    const double fx = x - x0, fy = y - y0;
    return (1 - fy) * ((1 - fx) * flat.modulation(x0, y0) + fx * flat.modulation(x0 + 1, y0)) +
           fy * ((1 - fx) * flat.modulation(x0, y0 + 1) + fx * flat.modulation(x0 + 1, y0 + 1));
  };
  std::vector<Eigen::Vector2d> edge;
  const double mu = o.panel_margin_px;
  for (int y = 1; y + 1 < flat.u.height; ++y)
    for (int x = 1; x + 1 < flat.u.width; ++x) {
      if (!valid(x, y)) continue;
      Eigen::Vector2d out_dir(0, 0);
      if (!valid(x - 1, y)) out_dir.x() -= 1;
      if (!valid(x + 1, y)) out_dir.x() += 1;
      if (!valid(x, y - 1)) out_dir.y() -= 1;
      if (!valid(x, y + 1)) out_dir.y() += 1;
      if (out_dir.squaredNorm() == 0) continue;
      const double uu = flat.u(x, y), vv = flat.v(x, y);
      if (uu < mu || vv < mu || uu > screen.width_px - 1 - mu || vv > screen.height_px - 1 - mu) continue;
      out_dir.normalize();
      Eigen::Vector2d px(x, y);
      if (have_mod) {
        // Half-modulation crossing along out_dir, from 4 px inside to 5 px outside.
        const double inside = mod_at(x - 4 * out_dir.x(), y - 4 * out_dir.y());
        const double outside = mod_at(x + 5 * out_dir.x(), y + 5 * out_dir.y());
        if (!std::isfinite(inside) || !std::isfinite(outside) || !(inside > 2 * outside)) continue;
        const double level = 0.5 * (inside + outside);
        double prev_t = -4, prev_m = inside, t_cross = std::nan("");
        for (double t = -3.75; t <= 5.0; t += 0.25) {
          const double m = mod_at(x + t * out_dir.x(), y + t * out_dir.y());
          if (!std::isfinite(m)) break;
          if (m < level) {
            t_cross = prev_t + (prev_m - level) / (prev_m - m) * (t - prev_t);
            break;
          }
          prev_t = t;
          prev_m = m;
        }
        if (!std::isfinite(t_cross)) continue;
        px += t_cross * out_dir;
      } else {
        px += o.mask_edge_offset_px * out_dir;
      }
      if (auto P = on_plane(px, 0.0)) edge.emplace_back(P->dot(a1), P->dot(a2));
    }
  if (edge.size() < 50)
    return Error{ErrorCode::kDegenerate, nm,
                 "the flat's edge is not visible (" + std::to_string(edge.size()) +
                     " edge pixels): centre the flat on the pins so that its rim reflects the panel"};
  std::vector<char> keep(edge.size(), 1);
  std::optional<Circle> c;
  for (int pass = 0; pass < 6; ++pass) {
    c = fit_circle(edge, keep);
    if (!c) break;
    std::vector<double> ad;
    for (std::size_t i = 0; i < edge.size(); ++i)
      if (keep[i]) ad.push_back(std::abs((edge[i] - c->c).norm() - c->r));
    std::nth_element(ad.begin(), ad.begin() + static_cast<std::ptrdiff_t>(ad.size() / 2), ad.end());
    const double tol = std::max(0.15, 4.0 * 1.4826 * ad[ad.size() / 2]);
    std::size_t changed = 0;
    for (std::size_t i = 0; i < edge.size(); ++i) {
      const char k = std::abs((edge[i] - c->c).norm() - c->r) <= tol;
      if (k != keep[i]) ++changed;
      keep[i] = k;
    }
    if (changed == 0) break;
  }
  if (!c) return Error{ErrorCode::kNumerical, nm, "the edge circle fit failed"};
  double ss = 0;
  std::size_t nk = 0;
  for (std::size_t i = 0; i < edge.size(); ++i)
    if (keep[i]) {
      const double e = (edge[i] - c->c).norm() - c->r;
      ss += e * e;
      ++nk;
    }
  out.edge_points = nk;
  out.edge_rms_mm = std::sqrt(ss / static_cast<double>(std::max<std::size_t>(nk, 1)));
  out.edge_diameter_mm = 2.0 * c->r;
  out.centre_std_mm = out.edge_rms_mm * std::sqrt(2.0 / static_cast<double>(std::max<std::size_t>(nk, 1)));
  if (std::abs(out.edge_diameter_mm - flat.diameter_mm) > o.max_diameter_error_mm)
    return Error{ErrorCode::kDegenerate, nm,
                 "the flat's edge fits a circle of " + std::to_string(out.edge_diameter_mm) + " mm, nominal " +
                     std::to_string(flat.diameter_mm) + " mm: wrong --flat-diameter-mm, or the rim is not visible"};
  const Eigen::Vector3d centre_face = (-d) * n + c->c.x() * a1 + c->c.y() * a2;  // on the plane n.X + d = 0
  Eigen::Vector3d origin = centre_face - flat.thickness_mm * n;
  Eigen::Vector3d y_axis;

  if (flat.fiducials.size() >= 2) {
    // Rigid 2D fit of the fiducials' stage coordinates to where they are.
    std::vector<Eigen::Vector2d> W, P;
    for (const Fiducial& f : flat.fiducials) {
      auto X = on_plane(f.pixel, f.world_z_mm - flat.thickness_mm);
      if (!X) return invalid(f.name, "the fiducial's pixel ray does not meet the support plane");
      W.push_back(f.world_xy_mm);
      P.emplace_back(X->dot(a1), X->dot(a2));
    }
    Eigen::Vector2d wm(0, 0), pm(0, 0);
    for (std::size_t i = 0; i < W.size(); ++i) {
      wm += W[i];
      pm += P[i];
    }
    wm /= static_cast<double>(W.size());
    pm /= static_cast<double>(W.size());
    Eigen::Matrix2d C = Eigen::Matrix2d::Zero();
    for (std::size_t i = 0; i < W.size(); ++i) C += (P[i] - pm) * (W[i] - wm).transpose();
    // The stage frame is right-handed with z = n: a proper rotation in the
    // (a1, a2) basis (a1 x a2 = n).
    const double ang = std::atan2(C(1, 0) - C(0, 1), C(0, 0) + C(1, 1));
    const Eigen::Matrix2d R2 = Eigen::Rotation2Dd(ang).toRotationMatrix();
    double fss = 0;
    for (std::size_t i = 0; i < W.size(); ++i) fss += (R2 * (W[i] - wm) + pm - P[i]).squaredNorm();
    out.fiducial_rms_mm = std::sqrt(fss / static_cast<double>(W.size()));
    double spread = 0;
    for (const Eigen::Vector2d& w : W) spread += (w - wm).squaredNorm();
    // With three or more fiducials the fit residual estimates their
    // measurement error; with two it is zero, so say nothing finer than
    // the edge fit does.
    const double nf = static_cast<double>(W.size());
    const double sigma = W.size() > 2 ? out.fiducial_rms_mm * std::sqrt(nf / (nf - 2.0)) : out.edge_rms_mm;
    out.orientation_std_deg = sigma / std::sqrt(std::max(spread, 1e-9)) * kRad2Deg;
    const Eigen::Vector2d o2 = pm - R2 * wm;  // world (0, 0) in plane coordinates
    const Eigen::Vector2d ex = R2.col(0), ey = R2.col(1);
    const Eigen::Vector3d o_face = (-d) * n + o2.x() * a1 + o2.y() * a2;
    out.fiducial_vs_edge_mm = (o_face - centre_face).norm();
    origin = o_face - flat.thickness_mm * n;
    out.centre_std_mm = sigma / std::sqrt(static_cast<double>(W.size()));
    y_axis = ey.x() * a1 + ey.y() * a2;
    (void)ex;
    out.orientation = "fiducials";
    if (out.fiducial_rms_mm > 0.5)
      out.warnings.push_back(nm + ": fiducials fit with RMS " + std::to_string(out.fiducial_rms_mm) +
                             " mm: check their stage coordinates");
  } else {
    if (!flat.notch)
      return invalid(nm, "the stage orientation needs the flat's notch or at least two fiducials");
    // Notch: the rejected edge points inside the circle, clustered in angle.
    std::vector<double> ang;
    std::vector<double> depth;
    for (std::size_t i = 0; i < edge.size(); ++i) {
      const Eigen::Vector2d q = edge[i] - c->c;
      const double e = q.norm() - c->r;
      if (e < -o.notch_min_depth_mm && e > -5.0) {
        ang.push_back(std::atan2(q.y(), q.x()));
        depth.push_back(-e);
      }
    }
    // The 2-degree window with the most inward depth.
    double best = 0, best_a = 0;
    for (double a0 : ang) {
      double s = 0;
      for (std::size_t k = 0; k < ang.size(); ++k)
        if (std::abs(std::remainder(ang[k] - a0, 2 * std::numbers::pi)) < 1.0 / kRad2Deg) s += depth[k];
      if (s > best) {
        best = s;
        best_a = a0;
      }
    }
    double sx = 0, sy = 0, sw = 0, n_in = 0;
    std::vector<double> members;
    for (std::size_t k = 0; k < ang.size(); ++k)
      if (std::abs(std::remainder(ang[k] - best_a, 2 * std::numbers::pi)) < 2.0 / kRad2Deg) {
        sx += depth[k] * std::cos(ang[k]);
        sy += depth[k] * std::sin(ang[k]);
        sw += depth[k];
        n_in += 1;
        members.push_back(ang[k]);
      }
    if (n_in < 3)
      return Error{ErrorCode::kDegenerate, nm,
                   "no notch found on the flat's edge: use a notched reference flat or give fiducials"};
    const double na = std::atan2(sy, sx);
    double va = 0;
    for (double a : members) va += std::pow(std::remainder(a - na, 2 * std::numbers::pi), 2);
    out.orientation_std_deg = std::sqrt(va / n_in) / std::sqrt(n_in) * kRad2Deg;
    (void)sw;
    const Eigen::Vector3d notch_dir = std::cos(na) * a1 + std::sin(na) * a2;
    y_axis = -notch_dir;
    out.orientation = "notch";
  }
  const Eigen::Vector3d z_axis = n;
  y_axis = (y_axis - y_axis.dot(z_axis) * z_axis).normalized();
  const Eigen::Vector3d x_axis = y_axis.cross(z_axis);
  out.R_wc.col(0) = x_axis;
  out.R_wc.col(1) = y_axis;
  out.R_wc.col(2) = z_axis;
  out.t_wc = origin;
  return out;
}

}  // namespace pmd
