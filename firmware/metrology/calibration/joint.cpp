#include "metrology/calibration/joint.hpp"

#include <algorithm>
#include <array>
#include <cstdio>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numbers>
#include <sstream>

#include <Eigen/Dense>
#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include "metrology/calibration/inverse_ray.hpp"
#include "metrology/calibration/rotation.hpp"

namespace pmd {

using calibration_detail::exp_so3;
using calibration_detail::kRad2Deg;

namespace {

using detail::MirrorFrame;
using detail::mirror_normal;
using detail::trace_residual;

constexpr int kIntr = 9;  // fx fy cx cy k1 k2 p1 p2 k3
constexpr std::array<const char*, kIntr> kIntrNames{"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"};

// Which of the nine intrinsics move, and together with which: `of[i]` is
// the tangent coordinate of intrinsic i, -1 where it is held. Square
// pixels give fx and fy one coordinate (fx = fy stays so).
struct IntrinsicsTangent {
  std::array<int, kIntr> of{};
  int size() const { return 1 + *std::max_element(of.begin(), of.end()); }
  // Whether intrinsic i is the first one of its coordinate (the one named
  // in the covariance and read back by Minus).
  bool first_of(int i) const {
    const int t = of[static_cast<std::size_t>(i)];
    return t >= 0 && std::find(of.begin(), of.end(), t) == of.begin() + i;
  }
};

IntrinsicsTangent intrinsics_tangent(const JointOptions& o) {
  IntrinsicsTangent t;
  int next = 0;
  for (int i = 0; i < kIntr; ++i) {
    const bool held = (o.fix_tangential && (i == 6 || i == 7)) || (o.fix_k3 && i == 8);
    t.of[static_cast<std::size_t>(i)] = held ? -1 : (o.square_pixels && i == 1) ? t.of[0] : next++;
  }
  return t;
}

// The intrinsics block moved along IntrinsicsTangent's coordinates: a
// linear map, x + B delta, with B's columns the 0/1 patterns of `of`.
class IntrinsicsManifold final : public ceres::Manifold {
 public:
  explicit IntrinsicsManifold(const IntrinsicsTangent& t) : t_(t), n_(t.size()) {}
  int AmbientSize() const override { return kIntr; }
  int TangentSize() const override { return n_; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    for (int i = 0; i < kIntr; ++i) {
      const int k = t_.of[static_cast<std::size_t>(i)];
      x_plus_delta[i] = x[i] + (k >= 0 ? delta[k] : 0.0);
    }
    return true;
  }
  bool PlusJacobian(const double*, double* jacobian) const override {  // kIntr x n_, row-major
    std::fill(jacobian, jacobian + kIntr * n_, 0.0);
    for (int i = 0; i < kIntr; ++i)
      if (const int k = t_.of[static_cast<std::size_t>(i)]; k >= 0) jacobian[i * n_ + k] = 1.0;
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    for (int i = 0; i < kIntr; ++i)
      if (t_.first_of(i)) y_minus_x[t_.of[static_cast<std::size_t>(i)]] = y[i] - x[i];
    return true;
  }
  bool MinusJacobian(const double*, double* jacobian) const override {  // n_ x kIntr, row-major
    std::fill(jacobian, jacobian + n_ * kIntr, 0.0);
    for (int i = 0; i < kIntr; ++i)
      if (t_.first_of(i)) jacobian[t_.of[static_cast<std::size_t>(i)] * kIntr + i] = 1.0;
    return true;
  }

 private:
  IntrinsicsTangent t_;
  int n_;
};

// OpenCV's distortion (camera.hpp's distort()) of normalised coordinates,
// for any scalar type; K = [fx fy cx cy k1 k2 p1 p2 k3].
template <class T, class X>
void distort_t(const T* K, const X& x, const X& y, T& xd, T& yd) {
  const X r2 = x * x + y * y;
  const T radial = T(1) + r2 * (K[4] + r2 * (K[5] + r2 * K[8]));
  xd = x * radial + T(2) * K[6] * x * y + K[7] * (r2 + T(2) * x * x);
  yd = y * radial + K[6] * (r2 + T(2) * y * y) + T(2) * K[7] * x * y;
}

// A board corner seen in a view: X_c = R(aa) X_b + t projected with the
// intrinsics; the residual in units of the corner noise.
struct BoardCornerCost {
  double X[3];
  double px, py, skew, inv_sigma;
  template <class T>
  bool operator()(const T* K, const T* aa, const T* t, T* res) const {
    const T Xb[3] = {T(X[0]), T(X[1]), T(X[2])};
    T Xc[3];
    ceres::AngleAxisRotatePoint(aa, Xb, Xc);
    for (int k = 0; k < 3; ++k) Xc[k] += t[k];
    if (!(Xc[2] > T(0))) return false;
    const T x = Xc[0] / Xc[2], y = Xc[1] / Xc[2];
    T xd, yd;
    distort_t(K, x, y, xd, yd);
    res[0] = (K[0] * xd + T(skew) * yd + K[2] - T(px)) * T(inv_sigma);
    res[1] = (K[1] * yd + K[3] - T(py)) * T(inv_sigma);
    return true;
  }
};

// A mirror correspondence: the pixel's ray (through the current
// intrinsics) reflected by its mirror meets the screen; the residual is
// bundle.hpp's, in units of the screen noise. Blocks: intrinsics (9),
// screen rotation w (3), screen t (3), mirror (tilt a, tilt b, d).
class MirrorRayCost final : public ceres::CostFunction {
 public:
  MirrorRayCost(const Eigen::Matrix3d* R0, const MirrorFrame* frame, double skew, const Eigen::Vector2d& pixel,
                double xm, double ym, double z, double inv_sigma)
      : R0_(R0), frame_(frame), skew_(skew), px_(pixel.x()), py_(pixel.y()), xm_(xm), ym_(ym), z_(z),
        inv_sigma_(inv_sigma) {
    set_num_residuals(2);
    mutable_parameter_block_sizes()->assign({kIntr, 3, 3, 3});
  }

  bool Evaluate(double const* const* p, double* res, double** jac) const override {
    const double* K = p[0];
    // Undistorted normalised coordinates of the pixel, Newton in double.
    const double ydn = (py_ - K[3]) / K[1], xdn = (px_ - K[2] - skew_ * ydn) / K[0];
    double x = xdn, y = ydn;
    Eigen::Matrix2d Jd = Eigen::Matrix2d::Identity();
    using J2 = ceres::Jet<double, 2>;
    for (int it = 0; it < 30; ++it) {
      J2 dx, dy;
      const double Kd[kIntr] = {K[0], K[1], K[2], K[3], K[4], K[5], K[6], K[7], K[8]};
      J2 Kj[kIntr];
      for (int i = 0; i < kIntr; ++i) Kj[i] = J2(Kd[i]);
      distort_t(Kj, J2(x, 0), J2(y, 1), dx, dy);
      Jd << dx.v[0], dx.v[1], dy.v[0], dy.v[1];
      const Eigen::Vector2d f(dx.a - xdn, dy.a - ydn);
      if (!f.allFinite()) return false;
      const Eigen::Vector2d step = Jd.partialPivLu().solve(f);
      x -= step.x();
      y -= step.y();
      if (step.squaredNorm() < 1e-30) break;
    }
    if (!jac) {
      const double r[3] = {x, y, 1.0};
      double n[3];
      mirror_normal(*frame_, p[3], n);
      if (!trace_residual(*R0_, p[1], p[2], n, p[3][2], r, xm_, ym_, z_, res)) return false;
      res[0] *= inv_sigma_;
      res[1] *= inv_sigma_;
      return true;
    }
    // The same point with derivatives: one Newton step in Jets from the
    // converged (x, y). Its value is (x, y); its derivative with respect to
    // the intrinsics is -Jd^-1 d(distort(x, y) - xdn)/dK, the implicit
    // function theorem's.
    using J = ceres::Jet<double, kIntr + 9>;
    J Kj[kIntr], w[3], t[3], m[3];
    for (int i = 0; i < kIntr; ++i) Kj[i] = J(K[i], i);
    for (int i = 0; i < 3; ++i) {
      w[i] = J(p[1][i], kIntr + i);
      t[i] = J(p[2][i], kIntr + 3 + i);
      m[i] = J(p[3][i], kIntr + 6 + i);
    }
    const J ydj = (J(py_) - Kj[3]) / Kj[1];
    const J xdj = (J(px_) - Kj[2] - J(skew_) * ydj) / Kj[0];
    J fx, fy;
    distort_t(Kj, x, y, fx, fy);
    fx -= xdj;
    fy -= ydj;
    const Eigen::Matrix2d Ji = Jd.inverse();
    const J r[3] = {J(x) - (Ji(0, 0) * fx + Ji(0, 1) * fy), J(y) - (Ji(1, 0) * fx + Ji(1, 1) * fy), J(1.0)};
    J n[3], out[2];
    mirror_normal(*frame_, m, n);
    if (!trace_residual(*R0_, w, t, n, m[2], r, xm_, ym_, J(z_), out)) return false;
    const int sizes[4] = {kIntr, 3, 3, 3}, offsets[4] = {0, kIntr, kIntr + 3, kIntr + 6};
    for (int k = 0; k < 2; ++k) {
      res[k] = out[k].a * inv_sigma_;
      for (int b = 0; b < 4; ++b)
        if (jac[b])
          for (int i = 0; i < sizes[b]; ++i) jac[b][k * sizes[b] + i] = out[k].v[offsets[b] + i] * inv_sigma_;
    }
    return true;
  }

 private:
  const Eigen::Matrix3d* R0_;
  const MirrorFrame* frame_;
  double skew_, px_, py_, xm_, ym_, z_, inv_sigma_;
};

std::array<double, 3> log_so3(const Eigen::Matrix3d& R) {
  double Rm[9];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) Rm[c * 3 + r] = R(r, c);
  std::array<double, 3> aa{};
  ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(static_cast<const double*>(Rm)), aa.data());
  return aa;
}

}  // namespace

Expected<JointCalibration> refine_jointly(const CameraCalibration& cam, const ScreenModel& screen,
                                          std::span<const MirrorPlane> mirrors, double screen_sigma0_mm,
                                          std::span<const PoseObservations> poses, const JointOptions& o) {
  const auto t_start = std::chrono::steady_clock::now();
  PMD_TRY(validate(cam.camera, "camera"));
  PMD_TRY(validate(screen, "screen"));
  if (cam.corners.size() != cam.board_poses.size())
    return invalid("camera.board_poses", "one board pose per detected view");
  if (cam.corners.empty()) return invalid("camera.corners", "no board views");
  if (poses.empty()) return invalid("poses", "no mirror poses");
  if (mirrors.size() != poses.size()) return invalid("mirrors", "one mirror plane per pose");
  for (std::size_t k = 0; k < mirrors.size(); ++k) PMD_TRY(validate(mirrors[k], poses[k].name.c_str()));
  const double board_sigma = o.board_sigma_px > 0 ? o.board_sigma_px : cam.rms_px / std::sqrt(2.0);
  const double screen_sigma = o.screen_sigma_mm > 0 ? o.screen_sigma_mm : screen_sigma0_mm;
  if (!(board_sigma > 0) || !std::isfinite(board_sigma))
    return invalid("board_sigma_px", "must be > 0 (or the camera calibration's RMS > 0)");
  if (!(screen_sigma > 0) || !std::isfinite(screen_sigma))
    return invalid("screen_sigma_mm", "must be > 0 (or the screen adjustment's sigma0 > 0)");
  if (!(o.loss_scale_sigma > 0)) return invalid("loss_scale_sigma", "must be > 0");

  const CameraModel& c0 = cam.camera;
  std::array<double, kIntr> intr = {c0.K(0, 0), c0.K(1, 1), c0.K(0, 2), c0.K(1, 2), c0.dist[0],
                                    c0.dist[1], c0.dist[2],   c0.dist[3],   c0.dist[4]};
  if (o.square_pixels) intr[0] = intr[1] = 0.5 * (intr[0] + intr[1]);
  const double skew = c0.K(0, 1);
  std::vector<std::array<double, 3>> board_aa, board_t;
  for (const BoardPose& bp : cam.board_poses) {
    board_aa.push_back(log_so3(bp.R));
    board_t.push_back({bp.t.x(), bp.t.y(), bp.t.z()});
  }
  Eigen::Matrix3d R0 = screen.R_sc;
  double w[3] = {0, 0, 0};
  double t[3] = {screen.t_sc.x(), screen.t_sc.y(), screen.t_sc.z()};
  std::vector<MirrorFrame> frames(poses.size());
  std::vector<std::array<double, 3>> mp(poses.size());
  for (std::size_t k = 0; k < poses.size(); ++k) {
    frames[k].reset(mirrors[k].normal_c);
    mp[k] = {0.0, 0.0, mirrors[k].distance_mm};
  }

  ceres::HuberLoss loss(o.loss_scale_sigma);
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  for (std::size_t v = 0; v < cam.corners.size(); ++v) {
    const BoardCorners& bc = cam.corners[v];
    for (std::size_t i = 0; i < bc.size(); ++i) {
      auto* f = new BoardCornerCost{{bc.board_mm[i].x(), bc.board_mm[i].y(), bc.board_mm[i].z()},
                                    bc.pixel[i].x(),
                                    bc.pixel[i].y(),
                                    skew,
                                    1.0 / board_sigma};
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<BoardCornerCost, 2, kIntr, 3, 3>(f), &loss, intr.data(),
                               board_aa[v].data(), board_t[v].data());
    }
  }
  std::size_t mirror_rows = 0;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    const PoseObservations& p = poses[k];
    for (std::size_t i = 0; i < p.size(); ++i) {
      const double u = p.uv[i].x(), v = p.uv[i].y();
      const double z = screen.sag ? screen.sag->at(u, v) : 0.0;
      problem.AddResidualBlock(new MirrorRayCost(&R0, &frames[k], skew, p.pixel[i], u * screen.pitch_u_mm,
                                                 v * screen.pitch_v_mm, z, 1.0 / screen_sigma),
                               &loss, intr.data(), w, t, mp[k].data());
      ++mirror_rows;
    }
  }
  if (mirror_rows == 0) return invalid("poses", "no correspondences");
  const IntrinsicsTangent tangent = intrinsics_tangent(o);
  if (tangent.size() < kIntr) problem.SetManifold(intr.data(), new IntrinsicsManifold(tangent));

  ceres::Solver::Options so;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = 1e-12;
  so.parameter_tolerance = 1e-12;
  so.gradient_tolerance = 1e-14;
  so.num_threads = std::max(1, o.num_threads);
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary sum;
  ceres::Solve(so, &problem, &sum);
  if (!sum.IsSolutionUsable()) return Error{ErrorCode::kNumerical, "joint refinement", "Ceres failed: " + sum.message};

  // Re-centre the screen rotation and mirror tilts on the solution, so that
  // the covariance is in small rotations (rad) about the camera axes.
  R0 = exp_so3(w) * R0;
  w[0] = w[1] = w[2] = 0;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    Eigen::Vector3d n;
    mirror_normal(frames[k], mp[k].data(), n.data());
    frames[k].reset(n);
    mp[k][0] = mp[k][1] = 0;
  }

  JointCalibration out;
  out.board_sigma_px = board_sigma;
  out.screen_sigma_mm = screen_sigma;
  out.camera = c0;
  out.camera.K(0, 0) = intr[0];
  out.camera.K(1, 1) = intr[1];
  out.camera.K(0, 2) = intr[2];
  out.camera.K(1, 2) = intr[3];
  for (std::size_t k = 0; k < 5; ++k) out.camera.dist[k] = intr[4 + k];
  PMD_TRY(validate(out.camera, "camera"));
  out.screen = screen;
  out.screen.R_sc = R0;
  out.screen.t_sc = Eigen::Vector3d(t[0], t[1], t[2]);
  for (std::size_t k = 0; k < poses.size(); ++k) {
    MirrorPlane m{frames[k].n0, mp[k][2]};
    if (!(m.distance_mm > 0) || !m.normal_c.allFinite())
      return Error{ErrorCode::kNumerical, poses[k].name, "joint refinement moved the mirror through the camera centre"};
    out.mirrors.push_back(m);
  }
  for (std::size_t v = 0; v < board_aa.size(); ++v)
    out.board_poses.push_back({exp_so3(board_aa[v].data()), Eigen::Vector3d(board_t[v][0], board_t[v][1], board_t[v][2])});

  // Covariance: sigma0^2 (J^T J)^-1 of the normalised residuals, in the
  // tangent space (fixed intrinsics omitted).
  std::vector<double*> blocks{intr.data(), w, t};
  std::vector<std::string> names;
  for (int i = 0; i < kIntr; ++i)
    if (tangent.first_of(i))
      names.push_back(std::string("camera.") + (o.square_pixels && i == 0 ? "f" : kIntrNames[static_cast<std::size_t>(i)]));
  for (const char* s : {"screen.rot_x", "screen.rot_y", "screen.rot_z", "screen.t_x", "screen.t_y", "screen.t_z"})
    names.push_back(s);
  for (std::size_t k = 0; k < poses.size(); ++k) {
    blocks.push_back(mp[k].data());
    for (const char* s : {".tilt_a", ".tilt_b", ".distance"}) names.push_back(poses[k].name + s);
  }
  for (std::size_t v = 0; v < board_aa.size(); ++v) {
    blocks.push_back(board_aa[v].data());
    blocks.push_back(board_t[v].data());
    for (const char* s : {".rx", ".ry", ".rz", ".tx", ".ty", ".tz"}) names.push_back(cam.corners[v].name + s);
  }
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = blocks;
  eo.num_threads = so.num_threads;
  double cost = 0;
  ceres::CRSMatrix Jm;
  if (!problem.Evaluate(eo, &cost, nullptr, nullptr, &Jm))
    return Error{ErrorCode::kNumerical, "joint refinement", "could not evaluate the Jacobian at the solution"};
  const int np = Jm.num_cols;
  if (static_cast<std::size_t>(np) != names.size())
    return Error{ErrorCode::kInternal, "joint refinement", "parameter bookkeeping does not match the Jacobian"};
  Eigen::MatrixXd JtJ = Eigen::MatrixXd::Zero(np, np);
  for (int r = 0; r < Jm.num_rows; ++r) {
    const int b = Jm.rows[static_cast<std::size_t>(r)], e = Jm.rows[static_cast<std::size_t>(r) + 1];
    for (int a = b; a < e; ++a)
      for (int c = b; c < e; ++c)
        JtJ(Jm.cols[static_cast<std::size_t>(a)], Jm.cols[static_cast<std::size_t>(c)]) +=
            Jm.values[static_cast<std::size_t>(a)] * Jm.values[static_cast<std::size_t>(c)];
  }
  BundleSummary& S = out.summary;
  S.residuals = static_cast<std::size_t>(Jm.num_rows);
  S.parameters = static_cast<std::size_t>(np);
  S.iterations = static_cast<int>(sum.iterations.size()) - 1;
  S.initial_cost = sum.initial_cost;
  S.final_cost = cost;
  S.converged = sum.termination_type == ceres::CONVERGENCE;
  S.message = sum.message;
  Eigen::VectorXd dinv(np);
  for (int i = 0; i < np; ++i) dinv(i) = JtJ(i, i) > 0 ? 1.0 / std::sqrt(JtJ(i, i)) : 1.0;
  const Eigen::MatrixXd A = dinv.asDiagonal() * JtJ * dinv.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(A);
  const double lmin = es.eigenvalues()(0), lmax = es.eigenvalues()(np - 1);
  S.condition = lmin > 0 ? lmax / lmin : std::numeric_limits<double>::infinity();
  if (!(lmin > o.rank_tolerance * lmax)) {
    std::ostringstream os;
    os << "under-determined: the data do not fix";
    const Eigen::VectorXd nv = es.eigenvectors().col(0);
    int listed = 0;
    for (int i = 0; i < np; ++i)
      if (std::abs(nv(i)) > 0.25 && listed < 6) os << (listed++ ? ", " : " ") << names[static_cast<std::size_t>(i)];
    os << " (rank-deficient normal equations, condition " << S.condition << ")";
    return Error{ErrorCode::kDegenerate, "joint refinement", os.str()};
  }
  JointUncertainty& U = out.uncertainty;
  const double dof = static_cast<double>(Jm.num_rows - np);
  U.sigma0 = dof > 0 ? std::sqrt(2.0 * cost / dof) : std::numeric_limits<double>::quiet_NaN();
  const Eigen::MatrixXd Ainv =
      es.eigenvectors() * es.eigenvalues().cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
  const Eigen::MatrixXd C = U.sigma0 * U.sigma0 * (dinv.asDiagonal() * Ainv * dinv.asDiagonal());
  auto sd = [&](int i) { return std::sqrt(std::max(0.0, C(i, i))); };
  for (int i = 0; i < kIntr; ++i) {
    const int tc = tangent.of[static_cast<std::size_t>(i)];
    U.intrinsics[static_cast<std::size_t>(i)] = tc >= 0 ? sd(tc) : 0.0;
  }
  int col = tangent.size();
  for (int i = 0; i < 3; ++i) U.screen_rotation_deg(i) = sd(col++) * kRad2Deg;
  for (int i = 0; i < 3; ++i) U.screen_translation_mm(i) = sd(col++);
  for (std::size_t k = 0; k < poses.size(); ++k) {
    U.mirror_normal_deg.push_back(std::sqrt(std::max(0.0, C(col, col) + C(col + 1, col + 1))) * kRad2Deg);
    U.mirror_distance_mm.push_back(sd(col + 2));
    col += 3;
  }

  // Residuals at the solution: the mirrors' in mm on the screen, the
  // board's as OpenCV's RMS (2D error per corner).
  const auto rm = inverse_ray_residuals(out.camera, out.screen, out.mirrors, poses);
  for (std::size_t k = 0; k < poses.size(); ++k) out.residuals.push_back(residual_stats(poses[k].name, rm[k], out.screen));
  double ss = 0;
  std::size_t n = 0;
  for (std::size_t v = 0; v < cam.corners.size(); ++v)
    for (std::size_t i = 0; i < cam.corners[v].size(); ++i) {
      const Eigen::Vector3d Xc = out.board_poses[v].R * cam.corners[v].board_mm[i] + out.board_poses[v].t;
      ss += (project_camera(out.camera, Xc) - cam.corners[v].pixel[i]).squaredNorm();
      ++n;
    }
  out.board_rms_px = std::sqrt(ss / static_cast<double>(std::max<std::size_t>(n, 1)));
  S.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return out;
}

namespace {

// How far apart two screen models put the panel's pixels (camera frame,
// pose and sag together), RMS over a 17 x 11 grid of the panel.
double screen_points_rms_mm(const ScreenModel& a, const ScreenModel& b) {
  double ss = 0;
  int n = 0;
  for (int j = 0; j <= 10; ++j)
    for (int i = 0; i <= 16; ++i) {
      const double u = (a.width_px - 1.0) * i / 16.0, v = (a.height_px - 1.0) * j / 10.0;
      ss += (screen_point_camera(a, u, v) - screen_point_camera(b, u, v)).squaredNorm();
      ++n;
    }
  return std::sqrt(ss / n);
}

}  // namespace

void adopt_joint(ScreenCalibration& cal, const JointCalibration& joint, std::span<const PoseObservations> poses) {
  cal.camera = joint.camera;
  cal.screen = joint.screen;
  cal.mirrors = joint.mirrors;
  BundleResult& b = cal.bundle;
  b.camera = joint.camera;
  b.screen = joint.screen;
  b.mirrors = joint.mirrors;
  b.residuals = joint.residuals;
  b.residual_mm = inverse_ray_residuals(joint.camera, joint.screen, joint.mirrors, poses);
  const JointUncertainty& u = joint.uncertainty;
  b.uncertainty.screen_rotation_deg = u.screen_rotation_deg;
  b.uncertainty.screen_translation_mm = u.screen_translation_mm;
  b.uncertainty.mirror_normal_deg = u.mirror_normal_deg;
  b.uncertainty.mirror_distance_mm = u.mirror_distance_mm;
  b.summary = joint.summary;
  cal.rounds.push_back(joint.summary);
  cal.time_s += joint.summary.time_s;
}

Expected<ScreenCalibration> calibrate_screen_jointly(const CameraCalibration& board, const ScreenModel& panel,
                                                     std::span<const PoseObservations> poses,
                                                     const ScreenCalibrationOptions& options,
                                                     const JointOptions& joint_options, JointCalibration* joint_out) {
  ScreenCalibrationOptions flat = options;
  flat.fit_sag = false;
  PMD_TRY_ASSIGN(ScreenCalibration cal, calibrate_screen(board.camera, panel, poses, flat));
  PMD_TRY_ASSIGN(JointCalibration joint,
                 refine_jointly(board, cal.screen, cal.mirrors, cal.bundle.uncertainty.sigma0, poses, joint_options));
  adopt_joint(cal, joint, poses);
  if (options.fit_sag) {
    ScreenCalibrationOptions sag = options;
    sag.initial_screen = joint.screen;
    sag.initial_mirrors = joint.mirrors;
    PMD_TRY_ASSIGN(ScreenCalibration s, calibrate_screen(joint.camera, panel, poses, sag));
    int rounds = 1;
    // A sag soaks up what the intrinsics lack and the intrinsics what the
    // sag lacks: alternate (the joint refinement holding the sag, the sag
    // fit holding the camera) until the screen's points stop moving.
    joint.sag_rounds = 1;
    // Later rounds refit the sag model the first one selected (BIC), not
    // every candidate again.
    sag.select_sag_degree = false;
    sag.sag.degree = std::max(s.sag_degree, 2);
    sag.sag_rounds = 1;
    double moved_mm = 0;
    bool settled = !s.screen.sag;
    while (!settled && rounds < joint_options.max_sag_rounds) {
      const ScreenModel before = s.screen;
      PMD_TRY_ASSIGN(joint, refine_jointly(board, s.screen, s.mirrors, s.bundle.uncertainty.sigma0, poses, joint_options));
      sag.initial_screen = joint.screen;
      sag.initial_mirrors = joint.mirrors;
      PMD_TRY_ASSIGN(s, calibrate_screen(joint.camera, panel, poses, sag));
      ++rounds;
      joint.sag_rounds = rounds;
      moved_mm = screen_points_rms_mm(before, s.screen);
      settled = !s.screen.sag || moved_mm < joint_options.sag_rounds_tolerance_mm;
    }
    if (!settled) {
      char w[200];
      std::snprintf(w, sizeof w,
                    "joint refinement: the panel's points still moved %.4f mm RMS in the last of %d sag rounds "
                    "(tolerance %.4f mm): the sag and the intrinsics are not settled",
                    moved_mm, rounds, joint_options.sag_rounds_tolerance_mm);
      s.warnings.push_back(w);
    }
    BundleUncertainty& u = s.bundle.uncertainty;
    const JointUncertainty& ju = joint.uncertainty;
    u.screen_rotation_deg = u.screen_rotation_deg.cwiseMax(ju.screen_rotation_deg);
    u.screen_translation_mm = u.screen_translation_mm.cwiseMax(ju.screen_translation_mm);
    for (std::size_t k = 0; k < u.mirror_normal_deg.size() && k < ju.mirror_normal_deg.size(); ++k) {
      u.mirror_normal_deg[k] = std::max(u.mirror_normal_deg[k], ju.mirror_normal_deg[k]);
      u.mirror_distance_mm[k] = std::max(u.mirror_distance_mm[k], ju.mirror_distance_mm[k]);
    }
    // The record of the first adjustment (without a sag, through the board
    // intrinsics) and every round, in order.
    s.residuals_flat = cal.residuals_flat;
    s.screen_flat = cal.screen_flat;
    s.mirrors_flat = cal.mirrors_flat;
    s.virtual_screens = cal.virtual_screens;
    s.closed_form = cal.closed_form;
    s.rounds.insert(s.rounds.begin(), cal.rounds.begin(), cal.rounds.end());
    s.time_s += cal.time_s;
    s.warnings.insert(s.warnings.begin(), cal.warnings.begin(), cal.warnings.end());
    cal = std::move(s);
  }
  if (joint_out) *joint_out = std::move(joint);
  return cal;
}

}  // namespace pmd
