#include "metrology/reconstruction/rc_kernels.hpp"

#include <cmath>
#include <limits>

// Built -O3 -fno-math-errno -fno-trapping-math -ffp-contract=off
// (CMakeLists.txt): the loops vectorise across nodes (the square roots,
// which errno would keep scalar, and the selects, which trapping math
// keeps as branches below AVX-512), and no two operations are contracted,
// so every lane rounds as the scalar code does. The pointers are
// __restrict: without it the loops are not vectorised at all.

namespace pmd::reconstruction_detail {

namespace {

// Row r of a 3 x 3 product M a, in the order of Eigen's at the baseline
// (rc_kernels.hpp).
PMD_INLINE double row0(const double (&m)[3], double a0, double a1, double a2) { return (m[0] * a0 + m[1] * a1) + m[2] * a2; }
PMD_INLINE double row2(const double (&m)[3], double a0, double a1, double a2) { return m[0] * a0 + (m[1] * a1 + m[2] * a2); }

PMD_INLINE void project_impl(const Projector& given, const double* __restrict x, double y, const double* __restrict z,
                             std::size_t n, double* __restrict px, double* __restrict py) {
  // A local copy: no store to px or py can change it, so its numbers stay
  // in registers across the loop.
  const Projector p = given;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double* d = p.dist;
  for (std::size_t k = 0; k < n; ++k) {
    const double xc = row0(p.R[0], x[k], y, z[k]) + p.t[0];
    const double yc = row0(p.R[1], x[k], y, z[k]) + p.t[1];
    const double zc = row2(p.R[2], x[k], y, z[k]) + p.t[2];
    // distort(), term for term (camera.cpp).
    const double xn = xc / zc, yn = yc / zc;
    const double r2 = xn * xn + yn * yn;
    const double radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
    const double xd = xn * radial + 2.0 * d[2] * xn * yn + d[3] * (r2 + 2.0 * xn * xn);
    const double yd = yn * radial + d[2] * (r2 + 2.0 * yn * yn) + 2.0 * d[3] * xn * yn;
    // Every operation done, then the results selected: no branch, so the
    // loop vectorises.
    const double xp = p.fx * xd + p.skew * yd + p.cx, yp = p.fy * yd + p.cy;
    const bool front = zc > 0;
    px[k] = front ? xp : nan;
    py[k] = front ? yp : nan;
  }
}

// v / |v|, or v when |v| is 0: Eigen's normalized().
PMD_INLINE void unit(double& a0, double& a1, double& a2) {
  const double n2 = (a0 * a0 + a1 * a1) + a2 * a2;
  const double n = std::sqrt(n2);
  const double b0 = a0 / n, b1 = a1 / n, b2 = a2 / n;  // divided first: selects, not branches
  const bool some = n2 > 0;
  a0 = some ? b0 : a0;
  a1 = some ? b1 : a1;
  a2 = some ? b2 : a2;
}

PMD_INLINE void slopes_impl(const Reflector& given, const double* __restrict x, double y, const double* __restrict z,
                            const double* __restrict u, const double* __restrict v, const double* __restrict sag,
                            std::size_t n, double* __restrict sx, double* __restrict sy) {
  const Reflector r = given;  // as in project_impl
  for (std::size_t k = 0; k < n; ++k) {
    // screen_point_camera, less t_wc, into the world.
    const double su = u[k] * r.pitch_u, sv = v[k] * r.pitch_v;
    const double p0 = row0(r.R_sc[0], su, sv, sag[k]) + r.t_sc[0] - r.t_wc[0];
    const double p1 = row0(r.R_sc[1], su, sv, sag[k]) + r.t_sc[1] - r.t_wc[1];
    const double p2 = row2(r.R_sc[2], su, sv, sag[k]) + r.t_sc[2] - r.t_wc[2];
    const double S0 = row0(r.R_cw[0], p0, p1, p2), S1 = row0(r.R_cw[1], p0, p1, p2), S2 = row2(r.R_cw[2], p0, p1, p2);
    // slopes_from_points (deflectometry.hpp).
    double c0 = r.C[0] - x[k], c1 = r.C[1] - y, c2 = r.C[2] - z[k];
    double s0 = S0 - x[k], s1 = S1 - y, s2 = S2 - z[k];
    unit(c0, c1, c2);
    unit(s0, s1, s2);
    const double a0 = c0 + s0, a1 = c1 + s1, a2 = c2 + s2;
    sx[k] = -a0 / a2;
    sy[k] = -a1 / a2;
  }
}

void project_baseline(const Projector& p, const double* x, double y, const double* z, std::size_t n, double* px,
                      double* py) {
  project_impl(p, x, y, z, n, px, py);
}
void slopes_baseline(const Reflector& r, const double* x, double y, const double* z, const double* u, const double* v,
                     const double* sag, std::size_t n, double* sx, double* sy) {
  slopes_impl(r, x, y, z, u, v, sag, n, sx, sy);
}

#if PMD_ISA_X86
PMD_TARGET_AVX2 void project_avx2(const Projector& p, const double* x, double y, const double* z, std::size_t n,
                                  double* px, double* py) {
  project_impl(p, x, y, z, n, px, py);
}
PMD_TARGET_AVX512 void project_avx512(const Projector& p, const double* x, double y, const double* z, std::size_t n,
                                      double* px, double* py) {
  project_impl(p, x, y, z, n, px, py);
}
PMD_TARGET_AVX2 void slopes_avx2(const Reflector& r, const double* x, double y, const double* z, const double* u,
                                 const double* v, const double* sag, std::size_t n, double* sx, double* sy) {
  slopes_impl(r, x, y, z, u, v, sag, n, sx, sy);
}
PMD_TARGET_AVX512 void slopes_avx512(const Reflector& r, const double* x, double y, const double* z, const double* u,
                                     const double* v, const double* sag, std::size_t n, double* sx, double* sy) {
  slopes_impl(r, x, y, z, u, v, sag, n, sx, sy);
}
#endif

void copy(const Eigen::Matrix3d& from, double (&to)[3][3]) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) to[i][j] = from(i, j);
}

}  // namespace

Projector projector(const CameraModel& camera) {
  Projector p;
  copy(camera.R_wc, p.R);
  for (int i = 0; i < 3; ++i) p.t[i] = camera.t_wc[i];
  for (int i = 0; i < 5; ++i) p.dist[i] = camera.dist[static_cast<std::size_t>(i)];
  p.fx = camera.K(0, 0);
  p.skew = camera.K(0, 1);
  p.cx = camera.K(0, 2);
  p.fy = camera.K(1, 1);
  p.cy = camera.K(1, 2);
  return p;
}

Reflector reflector(const CameraModel& camera, const ScreenModel& screen) {
  Reflector r;
  copy(screen.R_sc, r.R_sc);
  copy(camera.R_wc.transpose(), r.R_cw);
  const Eigen::Vector3d C = camera.center_w();
  for (int i = 0; i < 3; ++i) {
    r.t_sc[i] = screen.t_sc[i];
    r.t_wc[i] = camera.t_wc[i];
    r.C[i] = C[i];
  }
  r.pitch_u = screen.pitch_u_mm;
  r.pitch_v = screen.pitch_v_mm;
  return r;
}

void project_row(const Projector& p, const double* x, double y, const double* z, std::size_t n, double* px, double* py,
                 cpu::Isa isa) {
  PMD_DISPATCH(isa, project, p, x, y, z, n, px, py);
}

void project_row(const Projector& p, const double* x, double y, const double* z, std::size_t n, double* px,
                 double* py) {
  project_row(p, x, y, z, n, px, py, cpu::widest());
}

void slopes_row(const Reflector& r, const double* x, double y, const double* z, const double* u, const double* v,
                const double* sag, std::size_t n, double* sx, double* sy, cpu::Isa isa) {
  PMD_DISPATCH(isa, slopes, r, x, y, z, u, v, sag, n, sx, sy);
}

void slopes_row(const Reflector& r, const double* x, double y, const double* z, const double* u, const double* v,
                const double* sag, std::size_t n, double* sx, double* sy) {
  slopes_row(r, x, y, z, u, v, sag, n, sx, sy, cpu::widest());
}

}  // namespace pmd::reconstruction_detail
