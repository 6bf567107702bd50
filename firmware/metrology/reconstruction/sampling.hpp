// Sampling the decoded screen-coordinate maps (camera grid) at sub-pixel
// positions. Bicubic (Keys, a = -0.5) where the 4x4 neighbourhood is valid,
// bilinear where only the 2x2 one is, NaN otherwise: the decoded maps are
// smooth, and bilinear interpolation alone would bias the screen point by
// about h^2/8 times its curvature.
#pragma once

#include <cstddef>

#include <Eigen/Core>

#include "metrology/core/grid.hpp"
#include "metrology/core/isa.hpp"

namespace pmd {

// Both maps at (px, py); false if either is not available there.
bool sample_uv(const Image<float>& u, const Image<float>& v, double px, double py, double* u_out, double* v_out);

// sample_uv at n points (px[k], py[k]) at once: ok[k] says whether it
// sampled, u_out[k] and v_out[k] are then its numbers, bit for bit. The
// bicubic sums run across points (gathers), built per instruction set;
// where they fail, sample_uv itself decides (the bilinear fallback). Maps
// of different sizes take sample_uv point by point.
void sample_uv_many(const Image<float>& u, const Image<float>& v, const double* px, const double* py, std::size_t n,
                    double* u_out, double* v_out, unsigned char* ok, cpu::Isa isa);
void sample_uv_many(const Image<float>& u, const Image<float>& v, const double* px, const double* py, std::size_t n,
                    double* u_out, double* v_out, unsigned char* ok);  // the widest set this CPU runs

// The pixels and weights sample_uv uses at (px, py): a 4x4 block from
// (x0, y0) (Keys, n = 4) or a 2x2 one (bilinear, n = 2); w[j][i] weighs
// pixel (x0 + i, y0 + j). What the uncertainty propagation needs to know
// which decoded pixels (and how much of each) make a sampled coordinate.
struct SampleStencil {
  int x0 = 0, y0 = 0, n = 0;
  double w[4][4] = {};
};
bool sample_stencil(const Image<float>& u, const Image<float>& v, double px, double py, SampleStencil* stencil);

}  // namespace pmd
