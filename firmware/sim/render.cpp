#include "sim/render.hpp"


#include <algorithm>
#include <cmath>
#include <exception>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "json/json_fields.hpp"  // PMD_TRY
#include "sim/parallel.hpp"
#include "sim/rng.hpp"  // frame_seed
#include "sim/sensor.hpp"
#include "sim/trace.hpp"

namespace pmd::sim {

namespace {

// Interpolation cell between panel pixel centres for a coordinate inside
// the panel (-0.5 .. n-0.5): clamped to the centres 0 .. n-1, so the half
// pixel at each end shows the end pixel.
void panel_cell(double a, int n, std::int32_t& i, float& f) {
  const double c = std::clamp(a, 0.0, static_cast<double>(n - 1));
  const int k = std::min(static_cast<int>(c), n - 2);
  i = k;
  f = static_cast<float>(c - k);
}

struct Entry {
  std::uint32_t idx = 0;
  std::int32_t iu = 0, iv = 0, iu2 = 0, iv2 = 0;
  float fu = 0, fv = 0, fu2 = 0, fv2 = 0, w1 = 0, w2 = 0;
};

}  // namespace

Expected<Renderer> Renderer::create(const Scene& scene, int threads) {
  PMD_TRY(validate(scene));
  if (threads < 1) return invalid("threads", "must be >= 1");
  Renderer r;
  r.scene_ = scene;
  r.lut_.resize(256);
  for (int c = 0; c < 256; ++c)
    r.lut_[static_cast<std::size_t>(c)] = static_cast<float>(std::pow(c / 255.0, scene.render.panel_gamma));
  const std::optional<TraceCache> cache = trace_cache_from_env();
  const std::string key = cache ? trace_key(scene) : std::string();
  const std::size_t pixels = static_cast<std::size_t>(scene.camera.width) * static_cast<std::size_t>(scene.camera.height);
  if (cache) {
    if (auto hit = load_trace(*cache, key, pixels)) {
      r.t_ = std::move(*hit);
      return r;
    }
  }
  PMD_TRY_ASSIGN(r.t_, trace(scene, threads));
  if (cache) store_trace(*cache, key, r.t_);
  return r;
}

Expected<TraceTables> Renderer::trace(const Scene& scene, int threads) {
  const RenderSettings& rs = scene.render;
  TraceTables t;
  const int W = scene.camera.width, H = scene.camera.height;
  const int SW = scene.screen.width_px, SH = scene.screen.height_px;
  const double gain = rs.exposure * scene.reflectance;
  const double gain2 = scene.rear ? gain * scene.rear->m2_over_m1 : 0.0;
  t.has_rear = scene.rear.has_value() && gain2 > 0;
  std::vector<std::uint8_t> wafer(static_cast<std::size_t>(W) * static_cast<std::size_t>(H), 0);
  const int workers = std::clamp(threads, 1, H);
  std::vector<std::vector<Entry>> chunks(static_cast<std::size_t>(workers));
  const Tracer tracer(scene);
  try {
    detail::parallel_chunks(H, workers, [&](int y0, int y1, int k) {
      auto& out = chunks[static_cast<std::size_t>(k)];
      for (int y = y0; y < y1; ++y)
        for (int x = 0; x < W; ++x) {
          const auto p = tracer.trace(Eigen::Vector2d(x, y));
          if (!p) continue;
          const std::size_t idx = static_cast<std::size_t>(y) * static_cast<std::size_t>(W) + static_cast<std::size_t>(x);
          wafer[idx] = 1;
          // A scattering patch shows the diffuse level, like the stage.
          if (scatters(scene, p->point_w.x(), p->point_w.y())) {
            wafer[idx] = 0;
            continue;
          }
          const bool rear = t.has_rear && p->has_rear && p->rear_on_panel;
          if (!p->on_panel && !rear) continue;
          Entry e;
          e.idx = static_cast<std::uint32_t>(idx);
          if (p->on_panel) {
            panel_cell(p->uv.x(), SW, e.iu, e.fu);
            panel_cell(p->uv.y(), SH, e.iv, e.fv);
            e.w1 = static_cast<float>(gain);
          }
          if (rear) {
            panel_cell(p->uv_rear.x(), SW, e.iu2, e.fu2);
            panel_cell(p->uv_rear.y(), SH, e.iv2, e.fv2);
            e.w2 = static_cast<float>(gain2);
          }
          out.push_back(e);
        }
    });
  } catch (const std::exception&) {
    return error_of_current_exception("trace");  // a worker that could not start, or memory, or a bug
  }

  std::size_t n = 0;
  for (const auto& c : chunks) n += c.size();
  for (auto* v : {&t.iu, &t.iv, &t.iu2, &t.iv2}) v->reserve(n);
  for (auto* v : {&t.fu, &t.fv, &t.fu2, &t.fv2, &t.w1, &t.w2}) v->reserve(n);
  t.idx.reserve(n);
  for (const auto& c : chunks)
    for (const Entry& e : c) {
      t.idx.push_back(e.idx);
      t.iu.push_back(e.iu);
      t.iv.push_back(e.iv);
      t.fu.push_back(e.fu);
      t.fv.push_back(e.fv);
      t.w1.push_back(e.w1);
      if (t.has_rear) {
        t.iu2.push_back(e.iu2);
        t.iv2.push_back(e.iv2);
        t.fu2.push_back(e.fu2);
        t.fv2.push_back(e.fv2);
        t.w2.push_back(e.w2);
      }
    }
  t.base.resize(wafer.size());
  for (std::size_t i = 0; i < wafer.size(); ++i)
    t.base[i] = static_cast<float>(rs.dark_level_fs + (wafer[i] ? 0.0 : rs.stage_level_fs));
  return t;
}

std::vector<float> Renderer::luminance(std::span<const std::uint8_t> codes) const {
  std::vector<float> lum(codes.size());
  for (std::size_t i = 0; i < codes.size(); ++i) lum[i] = lut_[codes[i]];
  return lum;
}

Image<std::uint16_t> Renderer::profile_frame(Axis axis, std::span<const std::uint8_t> codes,
                                             std::uint64_t frame_index) const {
  const std::vector<float> lum = luminance(codes);
  const float* L = lum.data();
  const bool along_u = axis == Axis::kU;
  const std::int32_t* ia = along_u ? t_.iu.data() : t_.iv.data();
  const float* fa = along_u ? t_.fu.data() : t_.fv.data();
  std::vector<float> img = t_.base;
  const std::size_t n = t_.idx.size();
  for (std::size_t e = 0; e < n; ++e) {
    const float* l = L + ia[e];
    img[t_.idx[e]] += t_.w1[e] * (l[0] + fa[e] * (l[1] - l[0]));
  }
  if (t_.has_rear) {
    const std::int32_t* ib = along_u ? t_.iu2.data() : t_.iv2.data();
    const float* fb = along_u ? t_.fu2.data() : t_.fv2.data();
    for (std::size_t e = 0; e < n; ++e) {
      const float* l = L + ib[e];
      img[t_.idx[e]] += t_.w2[e] * (l[0] + fb[e] * (l[1] - l[0]));
    }
  }
  return finish(img, frame_index);
}

Image<std::uint16_t> Renderer::render_frame(const FringeFrame& frame, std::uint64_t frame_index) const {
  const bool along_u = frame.axis == Axis::kU;
  const int extent = along_u ? scene_.screen.width_px : scene_.screen.height_px;
  const std::vector<std::uint8_t> codes = pattern_profile(frame, extent, scene_.render.precomp_gamma);
  return profile_frame(frame.axis, codes, frame_index);
}

Expected<Image<std::uint16_t>> Renderer::render_profile(Axis axis, std::span<const std::uint8_t> codes,
                                                        std::uint64_t frame_index) const {
  const bool along_u = axis == Axis::kU;
  const int extent = along_u ? scene_.screen.width_px : scene_.screen.height_px;
  if (codes.size() != static_cast<std::size_t>(extent))
    return invalid("codes", "needs one code per panel " + std::string(along_u ? "column" : "row") + " (" +
                                std::to_string(extent) + "), got " + std::to_string(codes.size()));
  return profile_frame(axis, codes, frame_index);
}

Expected<Image<std::uint16_t>> Renderer::render_panel(std::span<const std::uint8_t> codes,
                                                      std::uint64_t frame_index) const {
  const std::size_t SW = static_cast<std::size_t>(scene_.screen.width_px);
  const std::size_t SH = static_cast<std::size_t>(scene_.screen.height_px);
  if (codes.size() != SW * SH)
    return invalid("codes", "needs width_px*height_px = " + std::to_string(SW * SH) + " codes, got " +
                                std::to_string(codes.size()));
  const float* lut = lut_.data();
  auto bilinear = [&](std::int32_t i, float fu, std::int32_t j, float fv) {
    const std::uint8_t* row0 = codes.data() + static_cast<std::size_t>(j) * SW + static_cast<std::size_t>(i);
    const std::uint8_t* row1 = row0 + SW;
    const float a = lut[row0[0]] + fu * (lut[row0[1]] - lut[row0[0]]);
    const float b = lut[row1[0]] + fu * (lut[row1[1]] - lut[row1[0]]);
    return a + fv * (b - a);
  };
  std::vector<float> img = t_.base;
  for (std::size_t e = 0; e < t_.idx.size(); ++e) {
    img[t_.idx[e]] += t_.w1[e] * bilinear(t_.iu[e], t_.fu[e], t_.iv[e], t_.fv[e]);
    if (t_.has_rear) img[t_.idx[e]] += t_.w2[e] * bilinear(t_.iu2[e], t_.fu2[e], t_.iv2[e], t_.fv2[e]);
  }
  return finish(img, frame_index);
}

Image<std::uint16_t> Renderer::finish(std::vector<float>& img, std::uint64_t frame_index) const {
  const RenderSettings& rs = scene_.render;
  const int W = scene_.camera.width, H = scene_.camera.height;
  if (rs.blur_sigma_px > 0) {
    cv::Mat m(H, W, CV_32F, img.data());
    cv::GaussianBlur(m, m, cv::Size(0, 0), rs.blur_sigma_px, rs.blur_sigma_px, cv::BORDER_REFLECT_101);
  }
  Image<std::uint16_t> out(W, H);
  expose(img, {rs.bit_depth, rs.dark_level_fs, rs.read_noise_fs, rs.full_well_e}, frame_seed(rs.seed, frame_index), out.data);
  return out;
}

Expected<RenderedSequence> render(const Scene& scene, int threads) {
  if (threads < 1) return invalid("threads", "must be >= 1");
  PMD_TRY_ASSIGN(const Renderer renderer, Renderer::create(scene, threads));
  RenderedSequence out;
  out.frames = scene.sequence.frames();
  out.images.resize(out.frames.size());
  try {
    detail::parallel_chunks(static_cast<int>(out.frames.size()), threads, [&](int b, int e, int) {
      for (int k = b; k < e; ++k)
        out.images[static_cast<std::size_t>(k)] =
            renderer.render_frame(out.frames[static_cast<std::size_t>(k)], static_cast<std::uint64_t>(k));
    });
  } catch (const std::exception&) {
    return error_of_current_exception("render");  // a worker that could not start, or memory, or a bug
  }
  return out;
}

}  // namespace pmd::sim
