// The arithmetic of an RC step (rc.cpp) across a row of grid nodes at a
// time, so that it vectorises across nodes: the reprojection of world
// points into the camera (paper eq. 8) and, once each node's screen point
// is sampled, the slopes of eq. 1. Each node's operations are those of
// project_world and of screen_point_camera + slopes_from_points, in the
// order Eigen 3.4 gives them at the x86-64 baseline (a 3 x 3 product's
// first two rows as (a0 + a1) + a2, its third as a0 + (a1 + a2); a norm as
// (x0^2 + x1^2) + x2^2), so the slopes are the same bits as those of the
// per-node Eigen code, and the same on every instruction set (cpu::Isa):
// a test compares them.
#pragma once

#include <cstddef>

#include "metrology/core/isa.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"

namespace pmd::reconstruction_detail {

// A camera's world -> pixel map as plain numbers.
struct Projector {
  double R[3][3] = {}, t[3] = {};  // X_c = R X_w + t
  double dist[5] = {};             // k1, k2, p1, p2, k3
  double fx = 0, skew = 0, cx = 0, fy = 0, cy = 0;
};
Projector projector(const CameraModel& camera);

// The pixels (px[k], py[k]) where the n world points (x[k], y, z[k]) are
// seen: project_world's, NaN behind the camera.
void project_row(const Projector& p, const double* x, double y, const double* z, std::size_t n, double* px,
                 double* py, cpu::Isa isa);
void project_row(const Projector& p, const double* x, double y, const double* z, std::size_t n, double* px,
                 double* py);  // the widest set this CPU runs

// A screen pixel -> the world point the camera sees, and the camera centre.
struct Reflector {
  double R_sc[3][3] = {}, t_sc[3] = {};  // screen -> camera
  double pitch_u = 0, pitch_v = 0;
  double R_cw[3][3] = {}, t_wc[3] = {};  // camera -> world: R_cw (X_c - t_wc)
  double C[3] = {};                      // the camera centre, world
};
Reflector reflector(const CameraModel& camera, const ScreenModel& screen);

// The slopes (sx[k], sy[k]) at the world points (x[k], y, z[k]) that
// reflect screen pixel (u[k], v[k]), whose sag is sag[k] (0 without).
void slopes_row(const Reflector& r, const double* x, double y, const double* z, const double* u, const double* v,
                const double* sag, std::size_t n, double* sx, double* sy, cpu::Isa isa);
void slopes_row(const Reflector& r, const double* x, double y, const double* z, const double* u, const double* v,
                const double* sag, std::size_t n, double* sx, double* sy);

}  // namespace pmd::reconstruction_detail
