#include "sim/trace.hpp"

#include <cmath>

#include <Eigen/Geometry>

#include "sim/parallel.hpp"

namespace pmd::sim {

bool on_panel(const ScreenModel& s, const Eigen::Vector2d& uv) {
  return uv.x() >= -0.5 && uv.x() <= s.width_px - 0.5 && uv.y() >= -0.5 && uv.y() <= s.height_px - 0.5;
}

Tracer::Tracer(const Scene& scene) : s_(scene), center_w_(scene.camera.center_w()) {}

namespace {
std::optional<Eigen::Vector2d> screen_hit(const Scene& s, const Eigen::Vector3d& origin_w, const Eigen::Vector3d& dir_w) {
  return intersect_screen(s.screen, s.camera.R_wc * origin_w + s.camera.t_wc, s.camera.R_wc * dir_w);
}
}  // namespace

std::optional<PixelTrace> Tracer::trace(const Eigen::Vector2d& px) const {
  const Eigen::Vector3d d = pixel_ray_world(s_.camera, px);
  const auto hit = intersect_surface(*s_.surface, center_w_, d);
  if (!hit || !s_.wafer.contains(hit->point.x(), hit->point.y())) return std::nullopt;

  PixelTrace p;
  p.pixel = px;
  p.point_w = hit->point;
  p.slope = {hit->hs.zx, hit->hs.zy};
  p.residual_mm = hit->residual_mm;
  p.iterations = hit->iterations;
  p.normal_w = Eigen::Vector3d(-hit->hs.zx, -hit->hs.zy, 1.0).normalized();
  p.incident_w = d;
  p.reflected_w = reflect(d, p.normal_w).normalized();
  if (const auto uv = screen_hit(s_, p.point_w, p.reflected_w)) {
    p.uv = *uv;
    p.on_panel = on_panel(s_.screen, p.uv);
  }

  if (s_.rear) {
    // Snell at the front surface; the ray crosses the layer twice and
    // leaves displaced along the tangential part of the incident direction.
    const double cos_i = std::min(1.0, -d.dot(p.normal_w));
    const double sin_i = std::sqrt(std::max(0.0, 1.0 - cos_i * cos_i));
    const double sin_t = sin_i / s_.rear->refractive_index;
    const double tan_t = sin_t / std::sqrt(1.0 - sin_t * sin_t);
    const Eigen::Vector3d tangential = d + cos_i * p.normal_w;  // |tangential| = sin_i
    const double tn = tangential.norm();
    const Eigen::Vector3d shift =
        tn > 1e-15 ? Eigen::Vector3d(2.0 * s_.rear->thickness_mm * tan_t / tn * tangential) : Eigen::Vector3d::Zero();
    p.rear_exit_w = p.point_w + shift;
    p.has_rear = s_.wafer.contains(p.rear_exit_w.x(), p.rear_exit_w.y());
    if (p.has_rear) {
      if (const auto uv2 = screen_hit(s_, p.rear_exit_w, p.reflected_w)) {
        p.uv_rear = *uv2;
        p.rear_on_panel = on_panel(s_.screen, p.uv_rear);
      }
    }
  }
  return p;
}

std::optional<PixelTrace> trace_pixel(const Scene& scene, const Eigen::Vector2d& px) {
  if (!scene.surface) return std::nullopt;
  return Tracer(scene).trace(px);
}

TruthMaps trace_all(const Scene& scene, int threads) {
  const int W = scene.camera.width, H = scene.camera.height;
  const float fnan = std::numeric_limits<float>::quiet_NaN();
  TruthMaps t;
  t.u = t.v = t.slope_x = t.slope_y = Image<float>(W, H, fnan);
  t.x = t.y = t.z = Image<double>(W, H, kNaN);
  if (!scene.surface || W <= 0 || H <= 0) return t;
  const Tracer tracer(scene);
  std::vector<int> wafer_count(static_cast<std::size_t>(std::max(threads, 1)), 0), panel_count = wafer_count;
  detail::parallel_chunks(H, threads, [&](int y0, int y1, int k) {
    for (int y = y0; y < y1; ++y)
      for (int x = 0; x < W; ++x) {
        const auto p = tracer.trace(Eigen::Vector2d(x, y));
        if (!p) continue;
        ++wafer_count[static_cast<std::size_t>(k)];
        t.x(x, y) = p->point_w.x();
        t.y(x, y) = p->point_w.y();
        t.z(x, y) = p->point_w.z();
        t.slope_x(x, y) = static_cast<float>(p->slope.x());
        t.slope_y(x, y) = static_cast<float>(p->slope.y());
        if (!p->on_panel || scatters(scene, p->point_w.x(), p->point_w.y())) continue;
        ++panel_count[static_cast<std::size_t>(k)];
        t.u(x, y) = static_cast<float>(p->uv.x());
        t.v(x, y) = static_cast<float>(p->uv.y());
      }
  });
  for (std::size_t k = 0; k < wafer_count.size(); ++k) {
    t.wafer_pixels += wafer_count[k];
    t.panel_pixels += panel_count[k];
  }
  return t;
}

}  // namespace pmd::sim
