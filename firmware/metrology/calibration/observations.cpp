#include "metrology/calibration/observations.hpp"

#include <algorithm>
#include <cmath>

namespace pmd {

namespace {

Expected<PoseObservations> collect(const Image<float>& u, const Image<float>& v, const Image<std::uint8_t>* reject,
                                   const std::string& name, int sw, int sh, const ObservationOptions& o) {
  if (o.stride_px < 1) return invalid("stride_px", "must be >= 1");
  if (u.width != v.width || u.height != v.height || u.size() == 0)
    return invalid(name, "u and v maps are empty or of different sizes");
  if (o.edge_margin_px < 0) return invalid("edge_margin_px", "must be >= 0");
  PoseObservations obs;
  obs.name = name;
  auto ok = [&](int x, int y) {
    return x >= 0 && y >= 0 && x < u.width && y < u.height && std::isfinite(u(x, y)) && std::isfinite(v(x, y)) &&
           (!reject || (*reject)(x, y) == 0);
  };
  // Distance to the nearest invalid pixel along rows and columns (a cheap
  // square erosion: every pixel of the (2m+1)^2 window must be valid).
  const int m = o.edge_margin_px;
  Image<std::uint8_t> good(u.width, u.height, 0);
  for (int y = 0; y < u.height; ++y)
    for (int x = 0; x < u.width; ++x) good(x, y) = ok(x, y) ? 1 : 0;
  if (m > 0) {
    Image<std::uint8_t> rows(u.width, u.height, 0);
    for (int y = 0; y < u.height; ++y) {
      int run = 0;  // valid pixels to the left, inclusive
      std::vector<int> left(static_cast<std::size_t>(u.width)), right(static_cast<std::size_t>(u.width));
      for (int x = 0; x < u.width; ++x) left[static_cast<std::size_t>(x)] = run = good(x, y) ? run + 1 : 0;
      run = 0;
      for (int x = u.width - 1; x >= 0; --x) right[static_cast<std::size_t>(x)] = run = good(x, y) ? run + 1 : 0;
      for (int x = 0; x < u.width; ++x)
        rows(x, y) = std::min(left[static_cast<std::size_t>(x)], right[static_cast<std::size_t>(x)]) > m ? 1 : 0;
    }
    for (int x = 0; x < u.width; ++x) {
      std::vector<int> up(static_cast<std::size_t>(u.height)), down(static_cast<std::size_t>(u.height));
      int run = 0;
      for (int y = 0; y < u.height; ++y) up[static_cast<std::size_t>(y)] = run = rows(x, y) ? run + 1 : 0;
      run = 0;
      for (int y = u.height - 1; y >= 0; --y) down[static_cast<std::size_t>(y)] = run = rows(x, y) ? run + 1 : 0;
      for (int y = 0; y < u.height; ++y)
        good(x, y) = std::min(up[static_cast<std::size_t>(y)], down[static_cast<std::size_t>(y)]) > m ? 1 : 0;
    }
  }
  const double umax = sw - 0.5, vmax = sh - 0.5;
  std::size_t finite = 0;
  for (int y = 0; y < u.height; ++y) {
    for (int x = 0; x < u.width; ++x) {
      if (!ok(x, y)) continue;
      ++finite;
      if (!good(x, y) || x % o.stride_px != 0 || y % o.stride_px != 0) continue;
      const double uu = u(x, y), vv = v(x, y);
      if (uu < -0.5 || uu > umax || vv < -0.5 || vv > vmax) continue;
      obs.pixel.emplace_back(x, y);
      obs.uv.emplace_back(uu, vv);
    }
  }
  if (finite == 0)
    return Error{ErrorCode::kDegenerate, name,
                 "no pixel decoded (NaN-only decode: is the mirror in place, the panel on, the exposure right?)"};
  if (obs.size() < o.min_observations)
    return Error{ErrorCode::kDegenerate, name,
                 "only " + std::to_string(obs.size()) + " valid correspondences at stride " +
                     std::to_string(o.stride_px) + " (need >= " + std::to_string(o.min_observations) +
                     "): the mirror's reflection of the panel covers too little of the image"};
  return obs;
}

}  // namespace

Expected<PoseObservations> observations_from_decode(const DecodeResult& d, const std::string& name, int sw, int sh,
                                                    const ObservationOptions& o) {
  const bool has_reject = d.reject.width == d.u.width && d.reject.height == d.u.height;
  return collect(d.u, d.v, has_reject ? &d.reject : nullptr, name, sw, sh, o);
}

Expected<PoseObservations> observations_from_maps(const Image<float>& u, const Image<float>& v, const std::string& name,
                                                  int sw, int sh, const ObservationOptions& o) {
  return collect(u, v, nullptr, name, sw, sh, o);
}

}  // namespace pmd
