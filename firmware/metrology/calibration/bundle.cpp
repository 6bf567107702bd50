#include "metrology/calibration/bundle.hpp"

#include <algorithm>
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

const char* to_string(BundleCost c) {
  switch (c) {
    case BundleCost::kInverseRay: return "inverse_ray";
    case BundleCost::kReprojection2D: return "reprojection_2d";
  }
  return "?";
}

const char* to_string(RobustLoss l) {
  switch (l) {
    case RobustLoss::kNone: return "none";
    case RobustLoss::kHuber: return "huber";
    case RobustLoss::kCauchy: return "cauchy";
  }
  return "?";
}

namespace {

using detail::MirrorFrame;
using detail::mirror_normal;
using detail::trace_residual;


struct InverseRayCost {
  const Eigen::Matrix3d* R0;
  const MirrorFrame* frame;
  double r[3];
  double xm, ym, z;
  template <class T>
  bool operator()(const T* w, const T* t, const T* m, T* res) const {
    T n[3];
    mirror_normal(*frame, m, n);
    return trace_residual(*R0, w, t, n, m[2], r, xm, ym, T(z), res);
  }
};

// The same with a sag increment basis . c added to z: parameter blocks w,
// t, m (autodiff, one Jet of 10 with z) and c (chain rule: dres/dc_k =
// dres/dz phi_k).
class InverseRaySagCost final : public ceres::CostFunction {
 public:
  InverseRaySagCost(const Eigen::Matrix3d* R0, const MirrorFrame* frame, const SagBasis* basis,
                    const Eigen::Vector3d& r, double u, double v, double xm, double ym, double z0)
      : R0_(R0), frame_(frame), basis_(basis), r_{r.x(), r.y(), r.z()}, u_(u), v_(v), xm_(xm), ym_(ym), z0_(z0) {
    set_num_residuals(2);
    auto* sizes = mutable_parameter_block_sizes();
    sizes->assign({3, 3, 3, static_cast<std::int32_t>(basis->size())});
  }
  bool Evaluate(double const* const* p, double* res, double** jac) const override {
    const std::size_t nt = basis_->size();
    double phi[128];
    basis_->eval(u_, v_, phi);
    double z = z0_;
    for (std::size_t k = 0; k < nt; ++k) z += phi[k] * p[3][k];
    if (!jac) {
      double n[3];
      mirror_normal(*frame_, p[2], n);
      return trace_residual(*R0_, p[0], p[1], n, p[2][2], r_, xm_, ym_, z, res);
    }
    using J = ceres::Jet<double, 10>;
    J w[3], t[3], m[3], n[3], out[2];
    for (int i = 0; i < 3; ++i) {
      w[i] = J(p[0][i], i);
      t[i] = J(p[1][i], 3 + i);
      m[i] = J(p[2][i], 6 + i);
    }
    const J zj(z, 9);
    mirror_normal(*frame_, m, n);
    if (!trace_residual(*R0_, w, t, n, m[2], r_, xm_, ym_, zj, out)) return false;
    for (int r = 0; r < 2; ++r) {
      res[r] = out[r].a;
      for (int b = 0; b < 3; ++b)
        if (jac[b])
          for (int i = 0; i < 3; ++i) jac[b][r * 3 + i] = out[r].v[3 * b + i];
      if (jac[3])
        for (std::size_t k = 0; k < nt; ++k) jac[3][static_cast<std::size_t>(r) * nt + k] = out[r].v[9] * phi[k];
    }
    return true;
  }

 private:
  const Eigen::Matrix3d* R0_;
  const MirrorFrame* frame_;
  const SagBasis* basis_;
  double r_[3];
  double u_, v_, xm_, ym_, z0_;
};

// The same residual with analytic derivatives. Everything that depends
// only on the current parameters (the screen rotation, its left Jacobian,
// each mirror's normal and its tilt derivatives) is computed once per
// evaluation point by the EvaluationCallback below, not once per pixel.
struct SharedState final : ceres::EvaluationCallback {
  const Eigen::Matrix3d* R0 = nullptr;
  const double* w = nullptr;
  const double* t = nullptr;
  const std::vector<MirrorFrame>* frames = nullptr;
  const std::vector<std::array<double, 3>>* mp = nullptr;

  Eigen::Matrix3d E, R0t, Rt, Jl;  // exp(-w), R0^T, R^T = R0^T exp(-w), J_l(-w)
  Eigen::Vector3d tv;
  struct Mirror {
    Eigen::Vector3d n, dn_da, dn_db;
    double d = 0;
  };
  std::vector<Mirror> mirrors;

  void PrepareForEvaluation(bool /*evaluate_jacobians*/, bool new_point) override {
    if (!new_point && !mirrors.empty()) return;
    const double mw[3] = {-w[0], -w[1], -w[2]};
    E = exp_so3(mw);
    R0t = R0->transpose();
    Rt = R0t * E;
    tv = Eigen::Vector3d(t[0], t[1], t[2]);
    // Left Jacobian of SO(3) at phi = -w.
    const Eigen::Vector3d phi(mw[0], mw[1], mw[2]);
    const double th = phi.norm();
    Eigen::Matrix3d K;
    K << 0, -phi.z(), phi.y(), phi.z(), 0, -phi.x(), -phi.y(), phi.x(), 0;
    if (th < 1e-8) {
      Jl = Eigen::Matrix3d::Identity() + 0.5 * K + K * K / 6.0;
    } else {
      Jl = Eigen::Matrix3d::Identity() + (1.0 - std::cos(th)) / (th * th) * K + (th - std::sin(th)) / (th * th * th) * K * K;
    }
    mirrors.resize(frames->size());
    for (std::size_t k = 0; k < frames->size(); ++k) {
      const MirrorFrame& f = (*frames)[k];
      const auto& m = (*mp)[k];
      const Eigen::Vector3d nu = f.n0 + m[0] * f.e1 + m[1] * f.e2;
      const double len = nu.norm();
      Mirror& M = mirrors[k];
      M.n = nu / len;
      const Eigen::Matrix3d P = (Eigen::Matrix3d::Identity() - M.n * M.n.transpose()) / len;
      M.dn_da = P * f.e1;
      M.dn_db = P * f.e2;
      M.d = m[2];
    }
  }
};

class InverseRayAnalyticCost final : public ceres::CostFunction {
 public:
  InverseRayAnalyticCost(const SharedState* st, std::size_t pose, const SagBasis* basis, const Eigen::Vector3d& r,
                         double u, double v, double xm, double ym, double z0)
      : st_(st), pose_(pose), basis_(basis), r_(r), u_(u), v_(v), xm_(xm), ym_(ym), z0_(z0) {
    set_num_residuals(2);
    auto* sizes = mutable_parameter_block_sizes();
    sizes->assign({3, 3, 3});
    if (basis_) sizes->push_back(static_cast<std::int32_t>(basis_->size()));
  }

  bool Evaluate(double const* const* p, double* res, double** jac) const override {
    const SharedState::Mirror& M = st_->mirrors[pose_];
    const double nr = M.n.dot(r_);
    if (!(nr < 0)) return false;
    const double s = -M.d / nr;
    const Eigen::Vector3d P = s * r_;
    const Eigen::Vector3d rr = r_ - 2.0 * nr * M.n;
    double z = z0_;
    double phi[128];
    const std::size_t nt = basis_ ? basis_->size() : 0;
    if (basis_) {
      basis_->eval(u_, v_, phi);
      for (std::size_t k = 0; k < nt; ++k) z += phi[k] * p[3][k];
    }
    const Eigen::Vector3d q1 = st_->E * (P - st_->tv), d1 = st_->E * rr;
    const Eigen::Vector3d os = st_->R0t * q1, ds = st_->R0t * d1;
    if (!(std::abs(ds.z()) > 1e-12)) return false;
    const double lam = (z - os.z()) / ds.z();
    res[0] = os.x() + lam * ds.x() - xm_;
    res[1] = os.y() + lam * ds.y() - ym_;
    if (!jac) return true;
    Eigen::Matrix<double, 2, 3> A;
    A << 1, 0, -ds.x() / ds.z(), 0, 1, -ds.y() / ds.z();
    const Eigen::Matrix<double, 2, 3> MR = A * st_->Rt;
    using RowJ = Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>>;
    if (jac[0]) {
      const Eigen::Vector3d h = q1 + lam * d1;
      Eigen::Matrix3d hx;
      hx << 0, -h.z(), h.y(), h.z(), 0, -h.x(), -h.y(), h.x(), 0;
      RowJ J0(jac[0]);
      J0 = A * st_->R0t * hx * st_->Jl;
    }
    if (jac[1]) {
      RowJ J1(jac[1]);
      J1 = -MR;
    }
    if (jac[2]) {
      const Eigen::Vector2d Mr = MR * r_, Mn = MR * M.n;
      // dP/dn = -(s/nr) r r^T, drr/dn = -2 (n r^T + nr I)
      const Eigen::Matrix<double, 2, 3> G = (-(s / nr) * Mr - 2.0 * lam * Mn) * r_.transpose() - 2.0 * lam * nr * MR;
      RowJ J(jac[2]);
      J.col(0) = G * M.dn_da;
      J.col(1) = G * M.dn_db;
      J.col(2) = -Mr / nr;
    }
    if (basis_ && jac[3]) {
      const double gx = ds.x() / ds.z(), gy = ds.y() / ds.z();
      for (std::size_t k = 0; k < nt; ++k) {
        jac[3][k] = gx * phi[k];
        jac[3][nt + k] = gy * phi[k];
      }
    }
    return true;
  }

 private:
  const SharedState* st_;
  std::size_t pose_;
  const SagBasis* basis_;
  Eigen::Vector3d r_;
  double u_, v_, xm_, ym_, z0_;
};

struct ReprojectionCost {
  const Eigen::Matrix3d* R0;
  const MirrorFrame* frame;
  double skew;
  double px, py, xm, ym, z;
  template <class T>
  bool operator()(const T* K, const T* w, const T* t, const T* m, T* res) const {
    const Eigen::Vector3d q0 = *R0 * Eigen::Vector3d(xm, ym, z);
    const T q[3] = {T(q0.x()), T(q0.y()), T(q0.z())};
    T X[3];
    ceres::AngleAxisRotatePoint(w, q, X);
    for (int k = 0; k < 3; ++k) X[k] += t[k];
    T n[3];
    mirror_normal(*frame, m, n);
    const T sd = n[0] * X[0] + n[1] * X[1] + n[2] * X[2] + m[2];
    T Xv[3];
    for (int k = 0; k < 3; ++k) Xv[k] = X[k] - T(2) * sd * n[k];
    if (!(Xv[2] > T(0))) return false;
    const T x = Xv[0] / Xv[2], y = Xv[1] / Xv[2];
    const T r2 = x * x + y * y;
    const T radial = T(1) + r2 * (K[4] + r2 * (K[5] + r2 * K[8]));
    const T xd = x * radial + T(2) * K[6] * x * y + K[7] * (r2 + T(2) * x * x);
    const T yd = y * radial + K[6] * (r2 + T(2) * y * y) + T(2) * K[7] * x * y;
    res[0] = K[0] * xd + T(skew) * yd + K[2] - T(px);
    res[1] = K[1] * yd + K[3] - T(py);
    return true;
  }
};

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  const std::size_t k = std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size() - 1) + 0.5));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

std::unique_ptr<ceres::LossFunction> make_loss(RobustLoss l, double scale) {
  switch (l) {
    case RobustLoss::kHuber: return std::make_unique<ceres::HuberLoss>(scale);
    case RobustLoss::kCauchy: return std::make_unique<ceres::CauchyLoss>(scale);
    case RobustLoss::kNone: break;
  }
  return nullptr;
}

}  // namespace

std::vector<std::vector<Eigen::Vector2f>> inverse_ray_residuals(const CameraModel& camera, const ScreenModel& screen,
                                                                std::span<const MirrorPlane> mirrors,
                                                                std::span<const PoseObservations> poses) {
  std::vector<std::vector<Eigen::Vector2f>> out(poses.size());
  const double w[3] = {0, 0, 0};
  const double t[3] = {screen.t_sc.x(), screen.t_sc.y(), screen.t_sc.z()};
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (std::size_t k = 0; k < poses.size() && k < mirrors.size(); ++k) {
    const PoseObservations& p = poses[k];
    const double n[3] = {mirrors[k].normal_c.x(), mirrors[k].normal_c.y(), mirrors[k].normal_c.z()};
    out[k].resize(p.size());
    for (std::size_t i = 0; i < p.size(); ++i) {
      const Eigen::Vector3d r = pixel_ray_camera(camera, p.pixel[i]);
      const double rr[3] = {r.x(), r.y(), r.z()};
      const double u = p.uv[i].x(), v = p.uv[i].y();
      const double z = screen.sag ? screen.sag->at(u, v) : 0.0;
      double res[2];
      if (trace_residual(screen.R_sc, w, t, n, mirrors[k].distance_mm, rr, u * screen.pitch_u_mm,
                         v * screen.pitch_v_mm, z, res))
        out[k][i] = Eigen::Vector2f(static_cast<float>(res[0]), static_cast<float>(res[1]));
      else
        out[k][i] = Eigen::Vector2f(nan, nan);
    }
  }
  return out;
}

PoseResiduals residual_stats(const std::string& name, const std::vector<Eigen::Vector2f>& r, const ScreenModel& screen) {
  PoseResiduals s;
  s.name = name;
  std::vector<double> mag;
  mag.reserve(r.size());
  double ss = 0, ss_px = 0;
  Eigen::Vector2d sum(0, 0);
  for (const Eigen::Vector2f& e : r) {
    if (!e.allFinite()) continue;
    const double m = e.cast<double>().norm();
    mag.push_back(m);
    ss += m * m;
    const double du = e.x() / screen.pitch_u_mm, dv = e.y() / screen.pitch_v_mm;
    ss_px += du * du + dv * dv;
    sum += e.cast<double>();
  }
  s.count = mag.size();
  if (mag.empty()) return s;
  const double n = static_cast<double>(mag.size());
  s.rms_mm = std::sqrt(ss / n);
  s.rms_px = std::sqrt(ss_px / n);
  s.mean_mm = sum / n;
  s.max_mm = *std::max_element(mag.begin(), mag.end());
  s.p95_mm = percentile(mag, 0.95);
  s.median_mm = percentile(std::move(mag), 0.5);
  return s;
}

Image<float> residual_image(const PoseObservations& pose, const std::vector<Eigen::Vector2f>& r, int w, int h,
                            int stride, double scale) {
  stride = std::max(1, stride);
  Image<float> img((w + stride - 1) / stride, (h + stride - 1) / stride, std::numeric_limits<float>::quiet_NaN());
  for (std::size_t i = 0; i < pose.size() && i < r.size(); ++i) {
    const int x = static_cast<int>(pose.pixel[i].x()) / stride, y = static_cast<int>(pose.pixel[i].y()) / stride;
    if (x < 0 || y < 0 || x >= img.width || y >= img.height || !r[i].allFinite()) continue;
    img(x, y) = static_cast<float>(r[i].cast<double>().norm() * scale);
  }
  return img;
}

Image<float> screen_residual_image(std::span<const PoseObservations> poses,
                                   const std::vector<std::vector<Eigen::Vector2f>>& r, const ScreenModel& screen,
                                   int bin_px, double scale) {
  bin_px = std::max(1, bin_px);
  const int nx = (screen.width_px + bin_px - 1) / bin_px, ny = (screen.height_px + bin_px - 1) / bin_px;
  std::vector<Eigen::Vector2d> sum(static_cast<std::size_t>(nx * ny), Eigen::Vector2d::Zero());
  std::vector<int> count(static_cast<std::size_t>(nx * ny), 0);
  for (std::size_t k = 0; k < poses.size() && k < r.size(); ++k)
    for (std::size_t i = 0; i < poses[k].size() && i < r[k].size(); ++i) {
      if (!r[k][i].allFinite()) continue;
      const int x = static_cast<int>(std::floor(poses[k].uv[i].x() / bin_px));
      const int y = static_cast<int>(std::floor(poses[k].uv[i].y() / bin_px));
      if (x < 0 || y < 0 || x >= nx || y >= ny) continue;
      sum[static_cast<std::size_t>(y * nx + x)] += r[k][i].cast<double>();
      ++count[static_cast<std::size_t>(y * nx + x)];
    }
  Image<float> img(nx, ny, std::numeric_limits<float>::quiet_NaN());
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) {
      const std::size_t i = static_cast<std::size_t>(y * nx + x);
      if (count[i] >= 3) img(x, y) = static_cast<float>((sum[i] / count[i]).norm() * scale);
    }
  return img;
}

Expected<BundleResult> bundle_adjust(const CameraModel& camera, const ScreenModel& screen,
                                     std::span<const MirrorPlane> mirrors, std::span<const PoseObservations> poses,
                                     const BundleOptions& o) {
  const auto t_start = std::chrono::steady_clock::now();
  PMD_TRY(validate(camera, "camera"));
  PMD_TRY(validate(screen, "screen"));
  if (poses.empty()) return invalid("poses", "no mirror poses");
  if (mirrors.size() != poses.size()) return invalid("mirrors", "one initial mirror plane per pose");
  for (std::size_t k = 0; k < mirrors.size(); ++k)
    PMD_TRY(validate(mirrors[k], poses[k].name.c_str()));
  const bool twod = o.cost == BundleCost::kReprojection2D;
  if (twod && o.fix_screen) return invalid("fix_screen", "not available with the 2D reprojection cost");
  const bool fit_sag = o.sag_degree >= 2;
  if (fit_sag && twod) return invalid("sag_degree", "the sag is fitted by the inverse ray cost only");
  std::optional<SagBasis> basis;
  std::vector<double> sag_c;
  if (fit_sag) {
    PMD_TRY_ASSIGN(basis, sag_basis_for(poses, o.sag_degree));
    if (basis->size() > 128) return invalid("sag_degree", "too many sag terms");
    sag_c.assign(basis->size(), 0.0);
  }

  // Parameters (see MirrorFrame and exp_so3): screen R = exp(w) R0.
  Eigen::Matrix3d R0 = screen.R_sc;
  double w[3] = {0, 0, 0};
  double t[3] = {screen.t_sc.x(), screen.t_sc.y(), screen.t_sc.z()};
  std::vector<MirrorFrame> frames(poses.size());
  std::vector<std::array<double, 3>> mp(poses.size());
  for (std::size_t k = 0; k < poses.size(); ++k) {
    frames[k].reset(mirrors[k].normal_c);
    mp[k] = {0.0, 0.0, mirrors[k].distance_mm};
  }
  std::array<double, 9> intr = {camera.K(0, 0), camera.K(1, 1), camera.K(0, 2), camera.K(1, 2), camera.dist[0],
                                camera.dist[1], camera.dist[2],   camera.dist[3],   camera.dist[4]};

  const double scale = twod ? o.loss_scale_px : o.loss_scale_mm;
  std::unique_ptr<ceres::LossFunction> loss = make_loss(o.loss, scale);
  const bool analytic = !twod && !o.autodiff;
  SharedState state;  // outlives the problem (declared first)
  state.R0 = &R0;
  state.w = w;
  state.t = t;
  state.frames = &frames;
  state.mp = &mp;
  ceres::Problem::Options po;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  if (analytic) po.evaluation_callback = &state;
  ceres::Problem problem(po);
  std::size_t nres = 0;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    const PoseObservations& p = poses[k];
    for (std::size_t i = 0; i < p.size(); ++i) {
      const double u = p.uv[i].x(), v = p.uv[i].y();
      const double xm = u * screen.pitch_u_mm, ym = v * screen.pitch_v_mm;
      const double z = screen.sag ? screen.sag->at(u, v) : 0.0;
      if (twod) {
        auto* f = new ReprojectionCost{&R0, &frames[k], camera.K(0, 1), p.pixel[i].x(), p.pixel[i].y(), xm, ym, z};
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<ReprojectionCost, 2, 9, 3, 3, 3>(f), loss.get(),
                                 intr.data(), w, t, mp[k].data());
      } else if (analytic) {
        const Eigen::Vector3d r = pixel_ray_camera(camera, p.pixel[i]);
        auto* f = new InverseRayAnalyticCost(&state, k, fit_sag ? &*basis : nullptr, r, u, v, xm, ym, z);
        if (fit_sag)
          problem.AddResidualBlock(f, loss.get(), w, t, mp[k].data(), sag_c.data());
        else
          problem.AddResidualBlock(f, loss.get(), w, t, mp[k].data());
      } else if (fit_sag) {
        const Eigen::Vector3d r = pixel_ray_camera(camera, p.pixel[i]);
        problem.AddResidualBlock(new InverseRaySagCost(&R0, &frames[k], &*basis, r, u, v, xm, ym, z), loss.get(), w, t,
                                 mp[k].data(), sag_c.data());
      } else {
        const Eigen::Vector3d r = pixel_ray_camera(camera, p.pixel[i]);
        auto* f = new InverseRayCost{&R0, &frames[k], {r.x(), r.y(), r.z()}, xm, ym, z};
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<InverseRayCost, 2, 3, 3, 3>(f), loss.get(), w, t,
                                 mp[k].data());
      }
      ++nres;
    }
  }
  if (nres == 0) return invalid("poses", "no correspondences");
  if (o.fix_screen) {
    problem.SetParameterBlockConstant(w);
    problem.SetParameterBlockConstant(t);
  }

  ceres::Solver::Options so;
  so.minimizer_type = ceres::TRUST_REGION;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = o.function_tolerance;
  so.parameter_tolerance = o.parameter_tolerance;
  so.gradient_tolerance = o.gradient_tolerance;
  so.num_threads = std::max(1, o.num_threads);
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary sum;
  ceres::Solve(so, &problem, &sum);
  if (!sum.IsSolutionUsable())
    return Error{ErrorCode::kNumerical, "bundle adjustment", "Ceres failed: " + sum.message};

  // Re-centre the parameterisation on the solution, so that the Jacobian
  // below is taken with respect to small rotations and tilts.
  R0 = exp_so3(w) * R0;
  w[0] = w[1] = w[2] = 0;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    Eigen::Vector3d n;
    mirror_normal(frames[k], mp[k].data(), n.data());
    frames[k].reset(n);
    mp[k][0] = mp[k][1] = 0;
  }

  BundleResult out;
  out.camera = camera;
  if (twod) {
    out.camera.K(0, 0) = intr[0];
    out.camera.K(1, 1) = intr[1];
    out.camera.K(0, 2) = intr[2];
    out.camera.K(1, 2) = intr[3];
    for (std::size_t k = 0; k < 5; ++k) out.camera.dist[k] = intr[4 + k];
  }
  out.screen = screen;
  out.screen.R_sc = R0;
  out.screen.t_sc = Eigen::Vector3d(t[0], t[1], t[2]);
  if (fit_sag) {
    out.screen.sag = add_sag(screen, *basis, sag_c, o.sag);
    out.sag_basis = basis;
    out.sag_coefficients = sag_c;
  }
  for (std::size_t k = 0; k < poses.size(); ++k) {
    MirrorPlane m{frames[k].n0, mp[k][2]};
    if (!(m.distance_mm > 0) || !m.normal_c.allFinite())
      return Error{ErrorCode::kNumerical, poses[k].name, "bundle adjustment moved the mirror through the camera centre"};
    out.mirrors.push_back(m);
  }

  // Jacobian at the solution (free blocks only), J^T J, its rank and the
  // covariance.
  std::vector<double*> blocks;
  std::vector<std::string> names;  // per column
  if (twod) {
    blocks.push_back(intr.data());
    for (const char* s : {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}) names.push_back(std::string("camera.") + s);
  }
  if (!o.fix_screen) {
    blocks.push_back(w);
    blocks.push_back(t);
    for (const char* s : {"screen.rot_x", "screen.rot_y", "screen.rot_z", "screen.t_x", "screen.t_y", "screen.t_z"})
      names.push_back(s);
  }
  for (std::size_t k = 0; k < poses.size(); ++k) {
    blocks.push_back(mp[k].data());
    for (const char* s : {".tilt_a", ".tilt_b", ".distance"}) names.push_back(poses[k].name + s);
  }
  if (fit_sag) {
    blocks.push_back(sag_c.data());
    for (const auto& tm : basis->terms)
      names.push_back("sag.P" + std::to_string(tm.first) + "P" + std::to_string(tm.second));
  }
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = blocks;
  eo.num_threads = so.num_threads;
  double cost = 0;
  ceres::CRSMatrix J;
  std::vector<double> rvec;
  if (!problem.Evaluate(eo, &cost, &rvec, nullptr, &J))
    return Error{ErrorCode::kNumerical, "bundle adjustment", "could not evaluate the Jacobian at the solution"};
  const int np = J.num_cols;
  Eigen::MatrixXd JtJ = Eigen::MatrixXd::Zero(np, np);
  for (int r = 0; r < J.num_rows; ++r) {
    const int b = J.rows[static_cast<std::size_t>(r)], e = J.rows[static_cast<std::size_t>(r) + 1];
    for (int a = b; a < e; ++a)
      for (int c = b; c < e; ++c)
        JtJ(J.cols[static_cast<std::size_t>(a)], J.cols[static_cast<std::size_t>(c)]) +=
            J.values[static_cast<std::size_t>(a)] * J.values[static_cast<std::size_t>(c)];
  }
  const std::size_t m_rows = static_cast<std::size_t>(J.num_rows);
  BundleSummary& S = out.summary;
  S.residuals = m_rows;
  S.parameters = static_cast<std::size_t>(np);
  S.iterations = static_cast<int>(sum.iterations.size()) - 1;
  S.initial_cost = sum.initial_cost;
  S.final_cost = cost;
  S.converged = sum.termination_type == ceres::CONVERGENCE;
  S.message = sum.message;

  Eigen::VectorXd dinv(np);
  bool zero_column = false;
  for (int i = 0; i < np; ++i) {
    if (!(JtJ(i, i) > 0)) {
      zero_column = true;
      dinv(i) = 1.0;
    } else {
      dinv(i) = 1.0 / std::sqrt(JtJ(i, i));
    }
  }
  const Eigen::MatrixXd A = dinv.asDiagonal() * JtJ * dinv.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(A);
  const double lmin = es.eigenvalues()(0), lmax = es.eigenvalues()(np - 1);
  S.condition = lmin > 0 ? lmax / lmin : std::numeric_limits<double>::infinity();
  if (zero_column || !(lmin > o.rank_tolerance * lmax)) {
    S.under_determined = true;
    const Eigen::VectorXd nv = es.eigenvectors().col(0);
    std::ostringstream os;
    os << "under-determined: the data do not fix";
    int listed = 0;
    for (int i = 0; i < np; ++i)
      if (std::abs(nv(i)) > 0.25 && listed < 6) {
        os << (listed++ ? ", " : " ") << names[static_cast<std::size_t>(i)];
      }
    os << " (rank-deficient normal equations, condition " << S.condition << ")";
    S.message = os.str();
  }

  BundleUncertainty& U = out.uncertainty;
  const double dof = static_cast<double>(m_rows) - static_cast<double>(np);
  U.sigma0 = dof > 0 ? std::sqrt(2.0 * cost / dof) : std::numeric_limits<double>::quiet_NaN();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (S.under_determined) {
    U.covariance = Eigen::MatrixXd::Constant(np, np, nan);
  } else {
    const Eigen::MatrixXd Ainv = es.eigenvectors() * es.eigenvalues().cwiseInverse().asDiagonal() *
                                 es.eigenvectors().transpose();
    const Eigen::MatrixXd bread = dinv.asDiagonal() * Ainv * dinv.asDiagonal();  // (J^T J)^-1
    U.covariance = U.sigma0 * U.sigma0 * bread;
    if (o.cluster_blocks > 0 && rvec.size() == m_rows) {
      // Clusters: per pose, a cluster_blocks x cluster_blocks tiling of
      // the camera image. Residual rows come two per observation, in the
      // order the blocks were added (pose by pose, observation by observation).
      const int nb = o.cluster_blocks;
      const double bw = static_cast<double>(camera.width) / nb, bh = static_cast<double>(camera.height) / nb;
      std::vector<int> cluster_of_row(m_rows, -1);
      std::size_t row = 0;
      for (std::size_t k = 0; k < poses.size(); ++k)
        for (std::size_t i = 0; i < poses[k].size(); ++i) {
          const int cx = std::clamp(static_cast<int>(poses[k].pixel[i].x() / bw), 0, nb - 1);
          const int cy = std::clamp(static_cast<int>(poses[k].pixel[i].y() / bh), 0, nb - 1);
          const int c = static_cast<int>(k) * nb * nb + cy * nb + cx;
          for (int d = 0; d < 2 && row < m_rows; ++d) cluster_of_row[row++] = c;
        }
      const int nc_all = static_cast<int>(poses.size()) * nb * nb;
      Eigen::MatrixXd g = Eigen::MatrixXd::Zero(np, nc_all);
      for (std::size_t r = 0; r < m_rows; ++r) {
        const int c = cluster_of_row[r];
        if (c < 0) continue;
        const int b = J.rows[r], e = J.rows[r + 1];
        for (int a = b; a < e; ++a) g(J.cols[static_cast<std::size_t>(a)], c) += J.values[static_cast<std::size_t>(a)] * rvec[r];
      }
      int used = 0;
      Eigen::MatrixXd meat = Eigen::MatrixXd::Zero(np, np);
      for (int c = 0; c < nc_all; ++c)
        if (g.col(c).squaredNorm() > 0) {
          meat += g.col(c) * g.col(c).transpose();
          ++used;
        }
      if (used > np) {
        const Eigen::MatrixXd robust = bread * meat * bread * (static_cast<double>(used) / (used - 1));
        if (!o.fix_screen) {
          const int t0 = twod ? 12 : 3;  // the screen translation's columns
          const double a = robust.block(t0, t0, 3, 3).trace(), b = U.covariance.block(t0, t0, 3, 3).trace();
          U.correlation_inflation = b > 0 ? a / b : 1.0;
        }
        U.covariance = robust;
        U.clusters = used;
      }
    }
  }
  auto sd = [&](int i) { return std::sqrt(std::max(0.0, U.covariance(i, i))); };
  int col = 0;
  if (twod) {
    for (std::size_t i = 0; i < 9; ++i) U.intrinsics[i] = sd(col++);
  }
  if (!o.fix_screen) {
    for (int i = 0; i < 3; ++i) U.screen_rotation_deg(i) = sd(col++) * kRad2Deg;
    for (int i = 0; i < 3; ++i) U.screen_translation_mm(i) = sd(col++);
  }
  for (std::size_t k = 0; k < poses.size(); ++k) {
    const double va = U.covariance(col, col), vb = U.covariance(col + 1, col + 1);
    U.mirror_normal_deg.push_back(std::sqrt(std::max(0.0, va + vb)) * kRad2Deg);
    U.mirror_distance_mm.push_back(sd(col + 2));
    col += 3;
  }
  if (fit_sag) {
    const int c0 = col;
    for (std::size_t k = 0; k < sag_c.size(); ++k) U.sag_coefficients.push_back(sd(col++));
    const int nt = static_cast<int>(sag_c.size());
    const Eigen::MatrixXd C = U.covariance.block(c0, c0, nt, nt);
    double ss = 0;
    int n = 0;
    Eigen::VectorXd phi(nt);
    for (int j = 0; j <= 20; ++j)
      for (int i = 0; i <= 20; ++i) {
        basis->eval(basis->u_min + (basis->u_max - basis->u_min) * i / 20.0,
                    basis->v_min + (basis->v_max - basis->v_min) * j / 20.0, phi.data());
        const double v = phi.dot(C * phi);
        ss += v;
        ++n;
        U.sag_max_std_mm = std::max(U.sag_max_std_mm, std::sqrt(std::max(0.0, v)));
      }
    U.sag_rms_std_mm = std::sqrt(std::max(0.0, ss / n));
  }
  if (S.under_determined)
    for (double* v : {&U.screen_rotation_deg(0), &U.screen_rotation_deg(1), &U.screen_rotation_deg(2),
                      &U.screen_translation_mm(0), &U.screen_translation_mm(1), &U.screen_translation_mm(2)})
      *v = nan;

  // Residuals of the solution in the screen plane (for 2D, through the
  // solution's own camera).
  out.residual_mm = inverse_ray_residuals(out.camera, out.screen, out.mirrors, poses);
  for (std::size_t k = 0; k < poses.size(); ++k) {
    out.residuals.push_back(residual_stats(poses[k].name, out.residual_mm[k], out.screen));
  }
  if (twod) {
    // The 2D cost per pose, camera px.
    std::vector<double> ss(poses.size(), 0.0);
    std::vector<double> res;
    ceres::Problem::EvaluateOptions e2;
    e2.apply_loss_function = false;
    e2.num_threads = so.num_threads;
    problem.Evaluate(e2, nullptr, &res, nullptr, nullptr);
    std::size_t idx = 0;
    for (std::size_t k = 0; k < poses.size(); ++k) {
      for (std::size_t i = 0; i < poses[k].size(); ++i, idx += 2) ss[k] += res[idx] * res[idx] + res[idx + 1] * res[idx + 1];
      out.residuals[k].rms_camera_px = std::sqrt(ss[k] / std::max<double>(1.0, static_cast<double>(poses[k].size())));
    }
  }
  S.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return out;
}

}  // namespace pmd
