#include "metrology/reconstruction/sampling.hpp"

#include <cmath>

namespace pmd {

namespace {

// Keys cubic convolution weights for fractional offset t in [0, 1).
void keys_weights(double t, double w[4]) {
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

}  // namespace pmd
