#include "metrology/reconstruction/sampling.hpp"

#include <cmath>
#include <cstddef>
#include <limits>

namespace pmd {

namespace {

// Keys cubic convolution weights for fractional offset t in [0, 1).
PMD_INLINE void keys_weights(double t, double w[4]) {
  const double a = -0.5;
  const double t2 = t * t, t3 = t2 * t;
  w[0] = a * (t3 - 2 * t2 + t);
  w[1] = (a + 2) * t3 - (a + 3) * t2 + 1;
  w[2] = -(a + 2) * t3 + (2 * a + 3) * t2 - a * t;
  w[3] = -a * (t3 - t2);
}

// The Keys interpolation of u and of v at one place, with the same
// weights, in one pass; false when a sample of either 4 x 4 is not
// finite. Tested on the sums, not sample by sample: a NaN or an infinity
// among the samples leaves the sum NaN or infinite whatever its weight
// (0 x inf is NaN), and sixteen finite floats cannot overflow a double;
// without the early exits the loops vectorise, and each sum is the same,
// term for term, as it was for one map at a time.
bool cubic_uv(const Image<float>& u, const Image<float>& v, int x0, int y0, const double wx[4], const double wy[4],
              double* u_out, double* v_out) {
  if (x0 < 1 || y0 < 1 || x0 + 2 >= u.width || y0 + 2 >= u.height || x0 + 2 >= v.width || y0 + 2 >= v.height)
    return false;
  double acc_u = 0, acc_v = 0;
  for (int j = 0; j < 4; ++j) {
    const float* row_u = &u(x0 - 1, y0 - 1 + j);
    const float* row_v = &v(x0 - 1, y0 - 1 + j);
    double ru = 0, rv = 0;
    for (int i = 0; i < 4; ++i) {
      ru += wx[i] * row_u[i];
      rv += wx[i] * row_v[i];
    }
    acc_u += wy[j] * ru;
    acc_v += wy[j] * rv;
  }
  if (!std::isfinite(acc_u) || !std::isfinite(acc_v)) return false;
  *u_out = acc_u;
  *v_out = acc_v;
  return true;
}

bool linear(const Image<float>& img, int x0, int y0, double fx, double fy, double* out) {
  if (x0 < 0 || y0 < 0 || x0 + 1 >= img.width || y0 + 1 >= img.height) return false;
  const double a = img(x0, y0), b = img(x0 + 1, y0), c = img(x0, y0 + 1), d = img(x0 + 1, y0 + 1);
  if (!std::isfinite(a) || !std::isfinite(b) || !std::isfinite(c) || !std::isfinite(d)) return false;
  *out = (1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d);
  return true;
}

// Where (px, py) falls: its cell's corner pixel, the fractions and the
// Keys weights; false off the image (or not finite).
struct Cell {
  int x0 = 0, y0 = 0;
  double fx = 0, fy = 0, wx[4] = {}, wy[4] = {};
};
bool locate(const Image<float>& img, double px, double py, Cell* c) {
  if (!std::isfinite(px) || !std::isfinite(py)) return false;
  const double fx0 = std::floor(px), fy0 = std::floor(py);
  if (fx0 < -1 || fy0 < -1 || fx0 > img.width || fy0 > img.height) return false;
  c->x0 = static_cast<int>(fx0);
  c->y0 = static_cast<int>(fy0);
  c->fx = px - fx0;
  c->fy = py - fy0;
  keys_weights(c->fx, c->wx);
  keys_weights(c->fy, c->wy);
  return true;
}

// sample_uv's first part across points, kChunk at a time: where each
// point falls and its bicubic sums, lane by lane in sample_uv's order
// (locate, keys_weights, cubic_uv's sums from 0, row by row). A point
// whose sums are its sample gets them; any other (off the image, outside
// the bicubic bounds, a sample not finite) gets NaN, and sample_uv decides
// for it. Every operation is done on every lane and the results selected,
// so that the loops vectorise, with gathers. Two loops: GCC 12 vectorises
// no gather whose index comes from a select in the same loop. Indices are
// int: an image has at most 2^28 pixels (limits.hpp).
constexpr std::size_t kChunk = 256;

struct Cells {
  int base[kChunk];             // the 4 x 4 block's first pixel; 0 where not inside
  double inside[kChunk];        // 1 where the block is in the image, else 0
  double wx[4][kChunk], wy[4][kChunk];
};

PMD_INLINE void locate_many(int width, int height, const double* __restrict px, const double* __restrict py,
                            std::size_t n, Cells* __restrict c) {
  const double w = width, h = height;
  for (std::size_t k = 0; k < n; ++k) {
    const double x = px[k], y = py[k];
    const double fx0 = std::floor(x), fy0 = std::floor(y);
    // & and |, not && and ||: no branch. locate()'s test, then cubic_uv's
    // bounds, compared in double (the same test for these integers).
    const bool located = std::isfinite(x) & std::isfinite(y) & !((fx0 < -1) | (fy0 < -1) | (fx0 > w) | (fy0 > h));
    const bool inside = located & (fx0 >= 1) & (fy0 >= 1) & (fx0 + 2 < w) & (fy0 + 2 < h);
    c->base[k] = static_cast<int>(inside ? fy0 - 1 : 0.0) * width + static_cast<int>(inside ? fx0 - 1 : 0.0);
    c->inside[k] = inside ? 1.0 : 0.0;
    double wx[4], wy[4];
    keys_weights(inside ? x - fx0 : 0.0, wx);
    keys_weights(inside ? y - fy0 : 0.0, wy);
    for (int i = 0; i < 4; ++i) {
      c->wx[i][k] = wx[i];
      c->wy[i][k] = wy[i];
    }
  }
}

// One row of a block, cubic_uv's sum from 0 in its order.
PMD_INLINE double row_sum(const Cells& c, std::size_t k, const float* __restrict img, int at) {
  double r = 0;
  r += c.wx[0][k] * img[at];
  r += c.wx[1][k] * img[at + 1];
  r += c.wx[2][k] * img[at + 2];
  r += c.wx[3][k] * img[at + 3];
  return r;
}

PMD_INLINE void cubic_many_impl(const float* __restrict u, const float* __restrict v, int width, int height,
                                const double* __restrict px, const double* __restrict py, std::size_t n,
                                double* __restrict u_out, double* __restrict v_out) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Cells c;
  for (std::size_t at = 0; at < n; at += kChunk) {
    const std::size_t m = n - at < kChunk ? n - at : kChunk;
    locate_many(width, height, px + at, py + at, m, &c);
    for (std::size_t k = 0; k < m; ++k) {
      // Written out: loops here would stay loops inside the loop over
      // points, which GCC then does not vectorise.
      const int r0 = c.base[k], r1 = r0 + width, r2 = r1 + width, r3 = r2 + width;
      double acc_u = 0, acc_v = 0;
      acc_u += c.wy[0][k] * row_sum(c, k, u, r0);
      acc_u += c.wy[1][k] * row_sum(c, k, u, r1);
      acc_u += c.wy[2][k] * row_sum(c, k, u, r2);
      acc_u += c.wy[3][k] * row_sum(c, k, u, r3);
      acc_v += c.wy[0][k] * row_sum(c, k, v, r0);
      acc_v += c.wy[1][k] * row_sum(c, k, v, r1);
      acc_v += c.wy[2][k] * row_sum(c, k, v, r2);
      acc_v += c.wy[3][k] * row_sum(c, k, v, r3);
      const bool sampled = (c.inside[k] != 0) & std::isfinite(acc_u) & std::isfinite(acc_v);
      u_out[at + k] = sampled ? acc_u : nan;
      v_out[at + k] = sampled ? acc_v : nan;
    }
  }
}

void cubic_many_baseline(const float* u, const float* v, int width, int height, const double* px, const double* py,
                         std::size_t n, double* u_out, double* v_out) {
  cubic_many_impl(u, v, width, height, px, py, n, u_out, v_out);
}
#if PMD_ISA_X86
PMD_TARGET_AVX2 void cubic_many_avx2(const float* u, const float* v, int width, int height, const double* px,
                                     const double* py, std::size_t n, double* u_out, double* v_out) {
  cubic_many_impl(u, v, width, height, px, py, n, u_out, v_out);
}
PMD_TARGET_AVX512 void cubic_many_avx512(const float* u, const float* v, int width, int height, const double* px,
                                         const double* py, std::size_t n, double* u_out, double* v_out) {
  cubic_many_impl(u, v, width, height, px, py, n, u_out, v_out);
}
#endif

void cubic_many(const float* u, const float* v, int width, int height, const double* px, const double* py,
                std::size_t n, double* u_out, double* v_out, cpu::Isa isa) {
  PMD_DISPATCH(isa, cubic_many, u, v, width, height, px, py, n, u_out, v_out);
}

}  // namespace

bool sample_uv(const Image<float>& u, const Image<float>& v, double px, double py, double* u_out, double* v_out) {
  Cell c;
  if (!locate(u, px, py, &c)) return false;
  if (cubic_uv(u, v, c.x0, c.y0, c.wx, c.wy, u_out, v_out)) return true;
  return linear(u, c.x0, c.y0, c.fx, c.fy, u_out) && linear(v, c.x0, c.y0, c.fx, c.fy, v_out);
}

bool sample_stencil(const Image<float>& u, const Image<float>& v, double px, double py, SampleStencil* s) {
  // The same decisions as sample_uv, returning the weights instead of the value.
  Cell c;
  if (!locate(u, px, py, &c)) return false;
  double unused, unused_v;
  if (cubic_uv(u, v, c.x0, c.y0, c.wx, c.wy, &unused, &unused_v)) {
    s->x0 = c.x0 - 1;
    s->y0 = c.y0 - 1;
    s->n = 4;
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 4; ++i) s->w[j][i] = c.wy[j] * c.wx[i];
    return true;
  }
  if (!(linear(u, c.x0, c.y0, c.fx, c.fy, &unused) && linear(v, c.x0, c.y0, c.fx, c.fy, &unused))) return false;
  s->x0 = c.x0;
  s->y0 = c.y0;
  s->n = 2;
  s->w[0][0] = (1 - c.fy) * (1 - c.fx);
  s->w[0][1] = (1 - c.fy) * c.fx;
  s->w[1][0] = c.fy * (1 - c.fx);
  s->w[1][1] = c.fy * c.fx;
  return true;
}

void sample_uv_many(const Image<float>& u, const Image<float>& v, const double* px, const double* py, std::size_t n,
                    double* u_out, double* v_out, unsigned char* ok, cpu::Isa isa) {
  // Smaller than a 4 x 4 block, no point has the bicubic sums, and the
  // kernel's stand-in index (0) of the points outside would not be safe.
  if (u.width != v.width || u.height != v.height || u.width < 4 || u.height < 4) {
    for (std::size_t k = 0; k < n; ++k) ok[k] = sample_uv(u, v, px[k], py[k], &u_out[k], &v_out[k]) ? 1 : 0;
    return;
  }
  cubic_many(u.data.data(), v.data.data(), u.width, u.height, px, py, n, u_out, v_out, isa);
  for (std::size_t k = 0; k < n; ++k)
    ok[k] = std::isfinite(u_out[k]) || sample_uv(u, v, px[k], py[k], &u_out[k], &v_out[k]) ? 1 : 0;
}

void sample_uv_many(const Image<float>& u, const Image<float>& v, const double* px, const double* py, std::size_t n,
                    double* u_out, double* v_out, unsigned char* ok) {
  sample_uv_many(u, v, px, py, n, u_out, v_out, ok, cpu::widest());
}

}  // namespace pmd
