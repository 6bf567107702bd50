#include "metrology/calibration/sag.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace pmd {

namespace {

double legendre(int n, double x) {
  double p0 = 1, p1 = x;
  if (n == 0) return p0;
  for (int k = 2; k <= n; ++k) {
    const double p2 = ((2 * k - 1) * x * p1 - (k - 1) * p0) / k;
    p0 = p1;
    p1 = p2;
  }
  return p1;
}

double median_of(std::vector<double> v) {
  if (v.empty()) return 0;
  const std::size_t k = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

std::vector<std::pair<int, int>> legendre_terms(int degree) {
  std::vector<std::pair<int, int>> t;
  for (int s = 2; s <= degree; ++s)
    for (int i = s; i >= 0; --i) t.emplace_back(i, s - i);
  return t;
}

void SagBasis::eval(double u, double v, double* phi) const {
  const double us = std::max(1.0, 0.5 * (u_max - u_min)), vs = std::max(1.0, 0.5 * (v_max - v_min));
  const double x = (std::clamp(u, u_min, u_max) - 0.5 * (u_min + u_max)) / us;
  const double y = (std::clamp(v, v_min, v_max) - 0.5 * (v_min + v_max)) / vs;
  double px[11], py[11];
  int maxdeg = 0;
  for (const auto& t : terms) maxdeg = std::max({maxdeg, t.first, t.second});
  for (int k = 0; k <= maxdeg && k <= 10; ++k) {
    px[k] = legendre(k, x);
    py[k] = legendre(k, y);
  }
  for (std::size_t k = 0; k < terms.size(); ++k) phi[k] = px[terms[k].first] * py[terms[k].second];
}

double SagBasis::value(double u, double v, std::span<const double> c) const {
  double phi[128];
  const std::size_t n = std::min<std::size_t>(size(), 128);
  eval(u, v, phi);
  double z = 0;
  for (std::size_t k = 0; k < n && k < c.size(); ++k) z += phi[k] * c[k];
  return z;
}

Expected<SagBasis> sag_basis_for(std::span<const PoseObservations> poses, int degree) {
  if (degree < 2 || degree > 10) return invalid("sag.degree", "must be 2 .. 10");
  SagBasis b;
  b.terms = legendre_terms(degree);
  b.u_min = b.v_min = 1e300;
  b.u_max = b.v_max = -1e300;
  std::size_t n = 0;
  for (const PoseObservations& p : poses)
    for (const Eigen::Vector2d& uv : p.uv) {
      b.u_min = std::min(b.u_min, uv.x());
      b.u_max = std::max(b.u_max, uv.x());
      b.v_min = std::min(b.v_min, uv.y());
      b.v_max = std::max(b.v_max, uv.y());
      ++n;
    }
  if (n < 10 * b.size() || !(b.u_max - b.u_min > 16) || !(b.v_max - b.v_min > 16))
    return Error{ErrorCode::kDegenerate, "sag", "the mirror poses see too little of the panel to fit its deformation"};
  return b;
}

SagGrid add_sag(const ScreenModel& screen, const SagBasis& basis, std::span<const double> c, const SagOptions& o) {
  SagGrid g;
  if (screen.sag) {
    g = *screen.sag;  // keep the existing nodes: this round refines them
  } else {
    const double u0 = std::max(0.0, basis.u_min - o.margin_px);
    const double u1 = std::min<double>(screen.width_px - 1, basis.u_max + o.margin_px);
    const double v0 = std::max(0.0, basis.v_min - o.margin_px);
    const double v1 = std::min<double>(screen.height_px - 1, basis.v_max + o.margin_px);
    g.nx = std::max(2, static_cast<int>(std::ceil((u1 - u0) / o.node_spacing_px)) + 1);
    g.ny = std::max(2, static_cast<int>(std::ceil((v1 - v0) / o.node_spacing_px)) + 1);
    g.u0 = u0;
    g.v0 = v0;
    g.du = (u1 - u0) / (g.nx - 1);
    g.dv = (v1 - v0) / (g.ny - 1);
    g.z_mm.assign(static_cast<std::size_t>(g.nx) * static_cast<std::size_t>(g.ny), 0.0);
  }
  // Outside the observed region the polynomial is not extrapolated: the
  // node takes the value at the nearest point of the region.
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i)
      g.z_mm[static_cast<std::size_t>(j * g.nx + i)] += basis.value(g.u0 + i * g.du, g.v0 + j * g.dv, c);
  return g;
}

Expected<SagFit> fit_sag_from_residuals(const CameraModel& camera, const ScreenModel& screen,
                                        std::span<const MirrorPlane> mirrors, std::span<const PoseObservations> poses,
                                        const SagOptions& o) {
  if (!(o.node_spacing_px > 0)) return invalid("sag.node_spacing_px", "must be > 0");
  if (mirrors.size() != poses.size()) return invalid("mirrors", "one mirror plane per pose");
  PMD_TRY_ASSIGN(SagBasis B, sag_basis_for(poses, o.degree));
  const std::size_t nt = B.size();

  // Per observation: the eq. 6 height and its weight tan^2(theta).
  struct Sample {
    double u, v, z, w;
  };
  std::vector<Sample> samples;
  const Eigen::Matrix3d Rt = screen.R_sc.transpose();
  for (std::size_t k = 0; k < poses.size(); ++k) {
    const MirrorPlane& m = mirrors[k];
    for (std::size_t i = 0; i < poses[k].size(); ++i) {
      const Eigen::Vector3d r = pixel_ray_camera(camera, poses[k].pixel[i]);
      const double nr = m.normal_c.dot(r);
      if (!(nr < 0)) continue;
      const Eigen::Vector3d P = (-m.distance_mm / nr) * r;
      const Eigen::Vector3d d = Rt * (r - 2.0 * nr * m.normal_c);
      const Eigen::Vector3d os = Rt * (P - screen.t_sc);
      if (!(std::abs(d.z()) > 1e-9)) continue;
      const double u = poses[k].uv[i].x(), v = poses[k].uv[i].y();
      const double z0 = screen.sag ? screen.sag->at(u, v) : 0.0;
      const double lam = (z0 - os.z()) / d.z();
      const Eigen::Vector2d D(os.x() + lam * d.x() - u * screen.pitch_u_mm, os.y() + lam * d.y() - v * screen.pitch_v_mm);
      const Eigen::Vector2d w = d.head<2>() / d.z();
      const double ww = w.squaredNorm();
      if (!(ww > 1e-12) || !D.allFinite()) continue;
      samples.push_back({u, v, -D.dot(w) / ww, ww});
    }
  }
  if (samples.size() < 10 * nt)
    return Error{ErrorCode::kDegenerate, "sag",
                 "too few observations (" + std::to_string(samples.size()) + ") to fit the screen deformation"};

  std::vector<char> keep(samples.size(), 1);
  Eigen::VectorXd c = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(nt));
  Eigen::VectorXd phi(static_cast<Eigen::Index>(nt));
  SagFit out;
  for (int pass = 0; pass < 2; ++pass) {
    Eigen::MatrixXd N = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(nt), static_cast<Eigen::Index>(nt));
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(nt));
    for (std::size_t i = 0; i < samples.size(); ++i) {
      if (!keep[i]) continue;
      B.eval(samples[i].u, samples[i].v, phi.data());
      N.selfadjointView<Eigen::Lower>().rankUpdate(phi, samples[i].w);
      rhs += samples[i].w * samples[i].z * phi;
    }
    N = Eigen::MatrixXd(N.selfadjointView<Eigen::Lower>());
    Eigen::LDLT<Eigen::MatrixXd> ldlt(N);
    if (ldlt.info() != Eigen::Success || !(ldlt.rcond() > 1e-12))
      return Error{ErrorCode::kDegenerate, "sag",
                   "the observed part of the panel is too small for a degree-" + std::to_string(o.degree) + " surface"};
    c = ldlt.solve(rhs);
    // sqrt(w) (z - fit) is the unexplained residual along the ray's
    // in-plane direction, mm on the screen.
    std::vector<double> res;
    double ss = 0, n = 0;
    for (std::size_t i = 0; i < samples.size(); ++i) {
      B.eval(samples[i].u, samples[i].v, phi.data());
      const double e = std::sqrt(samples[i].w) * (samples[i].z - phi.dot(c));
      if (!keep[i]) continue;
      res.push_back(std::abs(e));
      ss += e * e;
      n += 1;
    }
    out.fit_rms_mm = n > 0 ? std::sqrt(ss / n) : 0.0;
    if (pass == 1) break;
    const double sigma = 1.4826 * median_of(res);
    std::size_t dropped = 0;
    for (std::size_t i = 0; i < samples.size(); ++i) {
      B.eval(samples[i].u, samples[i].v, phi.data());
      const double e = std::sqrt(samples[i].w) * (samples[i].z - phi.dot(c));
      if (sigma > 0 && std::abs(e) > o.outlier_sigma * sigma) {
        keep[i] = 0;
        ++dropped;
      }
    }
    out.dropped = dropped;
    if (dropped == 0) break;
  }
  out.used = samples.size() - out.dropped;
  out.coefficients.assign(c.data(), c.data() + c.size());
  out.u_min = B.u_min;
  out.u_max = B.u_max;
  out.v_min = B.v_min;
  out.v_max = B.v_max;
  out.grid = add_sag(screen, B, out.coefficients, o);
  double imin = 1e300, imax = -1e300, tmin = 1e300, tmax = -1e300;
  const SagGrid& g = out.grid;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double inc = B.value(g.u0 + i * g.du, g.v0 + j * g.dv, out.coefficients);
      const double z = g.z_mm[static_cast<std::size_t>(j * g.nx + i)];
      imin = std::min(imin, inc);
      imax = std::max(imax, inc);
      tmin = std::min(tmin, z);
      tmax = std::max(tmax, z);
    }
  out.increment_pv_mm = imax - imin;
  out.pv_mm = tmax - tmin;
  return out;
}

SagGrid remove_plane(const SagGrid& s, double u_min, double u_max, double v_min, double v_max) {
  Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  for (int j = 0; j < s.ny; ++j)
    for (int i = 0; i < s.nx; ++i) {
      const double u = s.u0 + i * s.du, v = s.v0 + j * s.dv;
      if (u < u_min || u > u_max || v < v_min || v > v_max) continue;
      const Eigen::Vector3d a(1.0, u, v);
      N += a * a.transpose();
      rhs += a * s.z_mm[static_cast<std::size_t>(j * s.nx + i)];
    }
  SagGrid out = s;
  Eigen::LDLT<Eigen::Matrix3d> ldlt(N);
  if (ldlt.info() != Eigen::Success || !(ldlt.rcond() > 1e-14)) return out;
  const Eigen::Vector3d p = ldlt.solve(rhs);
  for (int j = 0; j < s.ny; ++j)
    for (int i = 0; i < s.nx; ++i)
      out.z_mm[static_cast<std::size_t>(j * s.nx + i)] -= p(0) + p(1) * (s.u0 + i * s.du) + p(2) * (s.v0 + j * s.dv);
  return out;
}

}  // namespace pmd
