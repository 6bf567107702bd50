// Internal to pmd_calibration (bundle.cpp, joint.cpp): the inverse ray
// trace of one pixel and the mirror parameterisation, shared so that the
// adjustment with fixed intrinsics and the joint one trace the same way.
#pragma once

#include <cmath>

#include <Eigen/Core>
#include <ceres/rotation.h>

namespace pmd::detail {

// A mirror normal as a perturbation of a reference: n = normalize(n0 + a e1
// + b e2) with e1, e2 orthonormal to n0, so (a, b) are small tilts (rad).
struct MirrorFrame {
  Eigen::Vector3d n0, e1, e2;
  void reset(const Eigen::Vector3d& n) {
    n0 = n.normalized();
    const Eigen::Vector3d h = std::abs(n0.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
    e1 = (h - h.dot(n0) * n0).normalized();
    e2 = n0.cross(e1);
  }
};

template <class T>
void mirror_normal(const MirrorFrame& f, const T* m, T* n) {
  for (int k = 0; k < 3; ++k) n[k] = T(f.n0[k]) + m[0] * T(f.e1[k]) + m[1] * T(f.e2[k]);
  using std::sqrt;
  const T len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  for (int k = 0; k < 3; ++k) n[k] /= len;
}

// The inverse ray trace of one pixel (eqs. 3-5): ray r from the camera
// centre, reflected by the plane (n, d), meets the screen plane z_s = z
// (the sag at the phase-matched point) of the screen R = exp(w) R0, t.
// Returns false if the ray misses the mirror front or runs parallel to
// the screen. The ray r may carry derivatives too (joint.cpp: it depends
// on the intrinsics).
template <class T, class R>
bool trace_residual(const Eigen::Matrix3d& R0, const T* w, const T* t, const T* n, const T& d, const R* r,
                    double xm, double ym, const T& z, T* res) {
  const T nr = n[0] * r[0] + n[1] * r[1] + n[2] * r[2];
  if (!(nr < T(0))) return false;
  const T s = -d / nr;
  T q[3], rr[3];
  for (int k = 0; k < 3; ++k) {
    q[k] = s * r[k] - t[k];
    rr[k] = r[k] - T(2) * nr * n[k];
  }
  const T mw[3] = {-w[0], -w[1], -w[2]};
  T q1[3], d1[3];
  ceres::AngleAxisRotatePoint(mw, q, q1);
  ceres::AngleAxisRotatePoint(mw, rr, d1);
  T os[3], ds[3];
  for (int i = 0; i < 3; ++i) {
    os[i] = T(R0(0, i)) * q1[0] + T(R0(1, i)) * q1[1] + T(R0(2, i)) * q1[2];
    ds[i] = T(R0(0, i)) * d1[0] + T(R0(1, i)) * d1[1] + T(R0(2, i)) * d1[2];
  }
  using std::abs;
  if (!(abs(ds[2]) > T(1e-12))) return false;
  const T lam = (z - os[2]) / ds[2];
  res[0] = os[0] + lam * ds[0] - T(xm);
  res[1] = os[1] + lam * ds[1] - T(ym);
  return true;
}

}  // namespace pmd::detail
