#include "common/plot.hpp"

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>


namespace pmd {

namespace {

// ---------------------------------------------------------------- style
const cv::Scalar kWhite(255, 255, 255);
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kInk(40, 40, 40);
const cv::Scalar kNoData(215, 215, 215);
const cv::Scalar kGridLine(228, 228, 228);
const cv::Scalar kOutline(60, 60, 60);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr int kSub = 4;                    // fractional bits for drawing
constexpr double kSubScale = 1 << kSub;

cv::Point sub(double x, double y) { return {cvRound(x * kSubScale), cvRound(y * kSubScale)}; }

// ---------------------------------------------------------------- text
struct Text {
  double scale;
  int thickness;
};

cv::Size text_size(const std::string& s, Text t) {
  int base = 0;
  return cv::getTextSize(s, kFont, t.scale, t.thickness, &base);
}

enum class Align { kLeft, kCenter, kRight };

// Draws s with its vertical centre at y.
void put(cv::Mat& img, const std::string& s, double x, double y, Text t, Align a, cv::Scalar colour = kInk) {
  const cv::Size sz = text_size(s, t);
  double x0 = x;
  if (a == Align::kCenter) x0 -= 0.5 * sz.width;
  if (a == Align::kRight) x0 -= sz.width;
  cv::putText(img, s, cv::Point(cvRound(x0), cvRound(y + 0.5 * sz.height)), kFont, t.scale, colour, t.thickness,
              cv::LINE_AA);
}

// Text rotated 90 deg counter-clockwise, centred on (x, y).
void put_vertical(cv::Mat& img, const std::string& s, double x, double y, Text t) {
  const cv::Size sz = text_size(s, t);
  cv::Mat tile(sz.height + 8, sz.width + 4, CV_8UC3, kWhite);
  cv::putText(tile, s, cv::Point(2, sz.height + 2), kFont, t.scale, kInk, t.thickness, cv::LINE_AA);
  cv::Mat rot;
  cv::rotate(tile, rot, cv::ROTATE_90_COUNTERCLOCKWISE);
  cv::Rect r(cvRound(x - 0.5 * rot.cols), cvRound(y - 0.5 * rot.rows), rot.cols, rot.rows);
  r &= cv::Rect(0, 0, img.cols, img.rows);
  if (r.area() <= 0) return;
  cv::Mat dst = img(r);
  cv::min(dst, rot(cv::Rect(r.x - cvRound(x - 0.5 * rot.cols), r.y - cvRound(y - 0.5 * rot.rows), r.width, r.height)),
          dst);
}

// ---------------------------------------------------------------- numbers
std::vector<double> nice_ticks(double lo, double hi, int min_count = 5) {
  std::vector<double> ticks;
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi)) return ticks;
  const double raw = (hi - lo) / min_count;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  double step = p;
  for (double m : {5.0, 2.5, 2.0, 1.0}) {
    const double s = m * p;
    if (std::floor(hi / s + 1e-9) - std::ceil(lo / s - 1e-9) + 1 >= min_count) {
      step = s;
      break;
    }
  }
  const double first = std::ceil(lo / step - 1e-9);
  for (double k = first; k * step <= hi + 1e-9 * step; k += 1.0) ticks.push_back(k * step);
  return ticks;
}

// Labels for a set of ticks: as many decimals as the step needs.
std::vector<std::string> tick_labels(const std::vector<double>& ticks) {
  std::vector<std::string> out;
  if (ticks.empty()) return out;
  const double step = ticks.size() > 1 ? std::abs(ticks[1] - ticks[0]) : std::max(std::abs(ticks[0]), 1.0);
  double big = 0;
  for (double t : ticks) big = std::max(big, std::abs(t));
  const bool sci = big >= 1e6 || step < 1e-4;
  int dec = 0;
  while (dec < 6) {
    const double s = step * std::pow(10.0, dec);
    if (std::abs(s - std::round(s)) < 1e-6 * std::max(1.0, s)) break;
    ++dec;
  }
  for (double t : ticks) {
    char buf[32];
    if (std::abs(t) < 1e-9 * step) t = 0.0;  // no "-0"
    if (sci)
      std::snprintf(buf, sizeof buf, "%.3g", t);
    else
      std::snprintf(buf, sizeof buf, "%.*f", dec, t);
    out.emplace_back(buf);
  }
  return out;
}

std::string fmt4(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

// ---------------------------------------------------------------- colours
cv::Mat diverging_lut() {
  // ColorBrewer RdBu, reversed (blue low, red high), RGB.
  static const std::array<std::array<double, 3>, 11> kAnchors{{{5, 48, 97},
                                                              {33, 102, 172},
                                                              {67, 147, 195},
                                                              {146, 197, 222},
                                                              {209, 229, 240},
                                                              {247, 247, 247},
                                                              {253, 219, 199},
                                                              {244, 165, 130},
                                                              {214, 96, 77},
                                                              {178, 24, 43},
                                                              {103, 0, 31}}};
  cv::Mat lut(256, 1, CV_8UC3);
  for (int k = 0; k < 256; ++k) {
    const double t = k / 255.0 * 10.0;
    const int a = std::min(9, static_cast<int>(t));
    const double f = t - a;
    cv::Vec3b& c = lut.at<cv::Vec3b>(k);
    for (int ch = 0; ch < 3; ++ch) {
      const double v = kAnchors[static_cast<std::size_t>(a)][static_cast<std::size_t>(ch)] * (1 - f) +
                       kAnchors[static_cast<std::size_t>(a + 1)][static_cast<std::size_t>(ch)] * f;
      c[2 - ch] = cv::saturate_cast<uchar>(v);  // to BGR
    }
  }
  return lut;
}

cv::Mat colorize(const cv::Mat& index, Colormap cm) {
  cv::Mat out;
  switch (cm) {
    case Colormap::kViridis: cv::applyColorMap(index, out, cv::COLORMAP_VIRIDIS); break;
    case Colormap::kDiverging: cv::applyColorMap(index, out, diverging_lut()); break;
    case Colormap::kAuto:
    case Colormap::kTurbo: cv::applyColorMap(index, out, cv::COLORMAP_TURBO); break;
  }
  return out;
}

// ---------------------------------------------------------------- axes
// Linear map between a value range and a pixel range (either direction).
struct Axis {
  double v0, v1;  // values at pixel p0 and p1
  double p0, p1;
  double px(double v) const { return p0 + (v - v0) / (v1 - v0) * (p1 - p0); }
};

void x_ticks(cv::Mat& img, const Axis& ax, double y_base, Text t, bool grid = false, double grid_top = 0) {
  const double lo = std::min(ax.v0, ax.v1), hi = std::max(ax.v0, ax.v1);
  const auto ticks = nice_ticks(lo, hi);
  const auto labels = tick_labels(ticks);
  const int len = std::max(4, cvRound(6 * t.scale / 0.45));
  for (std::size_t k = 0; k < ticks.size(); ++k) {
    const double x = ax.px(ticks[k]);
    if (grid) cv::line(img, sub(x, grid_top), sub(x, y_base), kGridLine, 1, cv::LINE_AA, kSub);
    cv::line(img, sub(x, y_base), sub(x, y_base + len), kInk, 1, cv::LINE_AA, kSub);
    put(img, labels[k], x, y_base + len + 4 + 0.5 * text_size(labels[k], t).height, t, Align::kCenter);
  }
}

void y_ticks(cv::Mat& img, const Axis& ay, double x_base, Text t, bool right_side, bool grid = false,
             double grid_end = 0) {
  const double lo = std::min(ay.v0, ay.v1), hi = std::max(ay.v0, ay.v1);
  const auto ticks = nice_ticks(lo, hi);
  const auto labels = tick_labels(ticks);
  const int len = std::max(4, cvRound(6 * t.scale / 0.45));
  for (std::size_t k = 0; k < ticks.size(); ++k) {
    const double y = ay.px(ticks[k]);
    if (grid) cv::line(img, sub(x_base, y), sub(grid_end, y), kGridLine, 1, cv::LINE_AA, kSub);
    if (right_side) {
      cv::line(img, sub(x_base, y), sub(x_base + len, y), kInk, 1, cv::LINE_AA, kSub);
      put(img, labels[k], x_base + len + 4, y, t, Align::kLeft);
    } else {
      cv::line(img, sub(x_base - len, y), sub(x_base, y), kInk, 1, cv::LINE_AA, kSub);
      put(img, labels[k], x_base - len - 4, y, t, Align::kRight);
    }
  }
}

// ---------------------------------------------------------------- heatmap
struct Raster {
  int cols = 0, rows = 0;                     // samples; row 0 drawn at the top
  std::function<double(int, int)> value;      // (col, row-from-top)
  double x_left, x_right, y_top, y_bottom;    // axis values at the panel edges
  std::string x_label, y_label;
  bool wafer = false;                         // x, y are world mm: outline possible
};

struct Layout {
  double f;  // font / margin scale
  int width, height, left, top, panel_w, panel_h;
};

Layout layout_for(double extent_x, double extent_y, int width_px) {
  Layout l;
  l.f = width_px / 900.0;
  l.width = width_px;
  l.left = cvRound(95 * l.f);
  const int right = cvRound(165 * l.f);
  l.top = cvRound(92 * l.f);
  const int bottom = cvRound(66 * l.f);
  l.panel_w = width_px - l.left - right;
  const double aspect = extent_x > 0 && extent_y > 0 ? extent_y / extent_x : 1.0;
  l.panel_h = std::clamp(cvRound(l.panel_w * aspect), cvRound(120 * l.f), 2 * l.panel_w);
  l.height = l.top + l.panel_h + bottom;
  return l;
}

Status check_width(int w, int lo) {
  if (w < lo || w > 4000) return invalid("width_px", "must be between " + std::to_string(lo) + " and 4000");
  return Status::Ok();
}

Expected<cv::Mat> render_heatmap(const Raster& r, const HeatmapOptions& o) {
  if (Status s = check_width(o.width_px, 400); !s) return s.error();
  if (!std::isfinite(o.scale) || o.scale == 0.0) return invalid("scale", "must be finite and non-zero");
  if (o.vmin && !std::isfinite(*o.vmin)) return invalid("vmin", "must be finite");
  if (o.vmax && !std::isfinite(*o.vmax)) return invalid("vmax", "must be finite");
  if (!(o.robust_percent >= 0.0 && o.robust_percent < 50.0))
    return invalid("robust_percent", "must be >= 0 and < 50");

  // Displayed values and their statistics.
  std::vector<double> shown(static_cast<std::size_t>(r.cols) * static_cast<std::size_t>(r.rows));
  double lo = INFINITY, hi = -INFINITY, sum = 0;
  std::size_t n = 0;
  for (int row = 0; row < r.rows; ++row)
    for (int col = 0; col < r.cols; ++col) {
      const double v = r.value(col, row) * o.scale;
      shown[static_cast<std::size_t>(row) * static_cast<std::size_t>(r.cols) + static_cast<std::size_t>(col)] = v;
      if (!std::isfinite(v)) continue;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
      sum += v;
      ++n;
    }
  double vmin = n ? lo : 0.0, vmax = n ? hi : 1.0;
  if (n && o.robust_percent > 0.0) {
    std::vector<double> finite;
    finite.reserve(n);
    for (double v : shown)
      if (std::isfinite(v)) finite.push_back(v);
    const auto at = [&](double q) {
      const auto k = static_cast<std::ptrdiff_t>(std::llround(q * static_cast<double>(finite.size() - 1)));
      std::nth_element(finite.begin(), finite.begin() + k, finite.end());
      return finite[static_cast<std::size_t>(k)];
    };
    vmin = at(o.robust_percent / 100.0);
    vmax = at(1.0 - o.robust_percent / 100.0);
  }
  if (o.symmetric) {
    const double m = std::max(std::abs(vmin), std::abs(vmax));
    vmin = -m;
    vmax = m;
  }
  if (o.vmin) vmin = *o.vmin;
  if (o.vmax) vmax = *o.vmax;
  if (o.vmin && o.vmax && !(*o.vmin < *o.vmax)) return invalid("vmin", "must be smaller than vmax");
  if (!(vmax > vmin)) {  // constant data: open the range a little
    const double pad = std::max(std::abs(vmin) * 0.01, 1e-12);
    vmin -= pad;
    vmax += pad;
  }
  const Colormap cm = o.colormap == Colormap::kAuto ? (o.symmetric ? Colormap::kDiverging : Colormap::kTurbo)
                                                    : o.colormap;

  const Layout L = layout_for(std::abs(r.x_right - r.x_left), std::abs(r.y_top - r.y_bottom), o.width_px);
  cv::Mat img(L.height, L.width, CV_8UC3, kWhite);
  const Text tick{0.45 * L.f, 1}, label{0.55 * L.f, 1}, title{0.75 * L.f, 2}, small{0.45 * L.f, 1};

  // Panel: nearest sample per screen pixel.
  cv::Mat index(L.panel_h, L.panel_w, CV_8UC1);
  cv::Mat nodata(L.panel_h, L.panel_w, CV_8UC1, cv::Scalar(0));
  for (int py = 0; py < L.panel_h; ++py) {
    const int row = std::min(r.rows - 1, static_cast<int>((py + 0.5) / L.panel_h * r.rows));
    for (int px = 0; px < L.panel_w; ++px) {
      const int col = std::min(r.cols - 1, static_cast<int>((px + 0.5) / L.panel_w * r.cols));
      const double v = shown[static_cast<std::size_t>(row) * static_cast<std::size_t>(r.cols) + static_cast<std::size_t>(col)];
      if (!std::isfinite(v)) {
        nodata.at<uchar>(py, px) = 255;
        index.at<uchar>(py, px) = 0;
      } else {
        index.at<uchar>(py, px) = cv::saturate_cast<uchar>((v - vmin) / (vmax - vmin) * 255.0);
      }
    }
  }
  cv::Mat panel = colorize(index, cm);
  panel.setTo(kNoData, nodata);
  const cv::Rect panel_rect(L.left, L.top, L.panel_w, L.panel_h);
  panel.copyTo(img(panel_rect));

  const Axis ax{r.x_left, r.x_right, static_cast<double>(L.left), static_cast<double>(L.left + L.panel_w)};
  const Axis ay{r.y_top, r.y_bottom, static_cast<double>(L.top), static_cast<double>(L.top + L.panel_h)};

  if (r.wafer && o.wafer_diameter_mm > 0) {
    const double rad = 0.5 * o.wafer_diameter_mm;
    cv::Mat roi = img(panel_rect);  // clip to the panel
    const double cx = ax.px(0.0) - L.left, cy = ay.px(0.0) - L.top;
    const double rx = std::abs(ax.px(rad) - ax.px(0.0)), ry = std::abs(ay.px(rad) - ay.px(0.0));
    const int thick = std::max(1, cvRound(1.6 * L.f));
    cv::ellipse(roi, sub(cx, cy), cv::Size(cvRound(rx * kSubScale), cvRound(ry * kSubScale)), 0, 0, 360, kOutline,
                thick, cv::LINE_AA, kSub);
    // Notch at -y: a small V pointing to the centre.
    const double ny = ay.px(-rad) - L.top, depth = 0.025 * ry, half = 0.02 * rx;
    const std::vector<cv::Point> v{sub(cx - half, ny), sub(cx, ny - depth * (ay.p1 > ay.p0 ? 1 : -1)),
                                   sub(cx + half, ny)};
    cv::polylines(roi, v, false, kOutline, thick, cv::LINE_AA, kSub);
  }
  cv::rectangle(img, panel_rect, kInk, 1);

  // Axes.
  x_ticks(img, ax, L.top + L.panel_h, tick);
  y_ticks(img, ay, L.left, tick, false);
  put(img, r.x_label, L.left + 0.5 * L.panel_w, L.height - 16 * L.f, label, Align::kCenter);
  put_vertical(img, r.y_label, 18 * L.f, L.top + 0.5 * L.panel_h, label);

  // Colorbar.
  const int bar_x = L.left + L.panel_w + cvRound(28 * L.f), bar_w = cvRound(24 * L.f);
  const int bar_top = L.top, bar_h = L.panel_h;
  cv::Mat grad(bar_h, 1, CV_8UC1);
  for (int k = 0; k < bar_h; ++k) grad.at<uchar>(k) = cv::saturate_cast<uchar>(255.0 * (bar_h - 1 - k) / std::max(1, bar_h - 1));
  cv::Mat bar;
  cv::resize(colorize(grad, cm), bar, cv::Size(bar_w, bar_h), 0, 0, cv::INTER_NEAREST);
  const cv::Rect bar_rect(bar_x, bar_top, bar_w, bar_h);
  bar.copyTo(img(bar_rect));
  cv::rectangle(img, bar_rect, kInk, 1);
  const Axis ab{vmax, vmin, static_cast<double>(bar_top), static_cast<double>(bar_top + bar_h - 1)};
  y_ticks(img, ab, bar_x + bar_w, tick, true);
  if (!o.unit.empty()) put(img, o.unit, bar_x + 0.5 * bar_w, L.top - 14 * L.f, label, Align::kCenter);

  // Title and statistics.
  put(img, o.title, 0.5 * L.width, 24 * L.f, title, Align::kCenter);
  if (o.show_stats) {
    std::string s;
    const std::string u = o.unit.empty() ? "" : " " + o.unit;
    if (n)
      s = "min " + fmt4(lo) + "   max " + fmt4(hi) + "   mean " + fmt4(sum / static_cast<double>(n)) + "   PV " +
          fmt4(hi - lo) + u + "   (" + std::to_string(n) + " valid)";
    else
      s = "no valid data";
    put(img, s, 0.5 * L.width, 52 * L.f, small, Align::kCenter, cv::Scalar(90, 90, 90));
  }
  return img;
}

Expected<std::vector<unsigned char>> encode_png(const cv::Mat& img) {
  std::vector<uchar> bytes;
  try {
    if (!cv::imencode(".png", img, bytes)) return Error{ErrorCode::kInternal, "png", "PNG encoding failed"};
  } catch (const cv::Exception& e) {
    return Error{ErrorCode::kInternal, "png", std::string("PNG encoding failed: ") + e.what()};
  }
  return std::vector<unsigned char>(bytes.begin(), bytes.end());
}

}  // namespace

// ---------------------------------------------------------------- public

PngSize heatmap_png_size(double extent_x, double extent_y, const HeatmapOptions& o) {
  const Layout l = layout_for(extent_x, extent_y, o.width_px);
  return {l.width, l.height};
}

namespace {

template <class T>
Expected<std::vector<unsigned char>> map_heatmap_png(const MapSamples<T>& m, const HeatmapOptions& o) {
  if (m.nx <= 0 || m.ny <= 0) return invalid("map", "is empty");
  if (m.values.size() != static_cast<std::size_t>(m.nx) * static_cast<std::size_t>(m.ny))
    return invalid("map", "value count does not match its grid");
  if (!(m.dx_mm > 0) || !(m.dy_mm > 0)) return invalid("map.grid", "spacing must be > 0");
  Raster r;
  r.cols = m.nx;
  r.rows = m.ny;
  r.value = [&m](int col, int row) {  // +y up
    return static_cast<double>(m.values[static_cast<std::size_t>(m.ny - 1 - row) * static_cast<std::size_t>(m.nx) + static_cast<std::size_t>(col)]);
  };
  r.x_left = m.x0_mm - 0.5 * m.dx_mm;
  r.x_right = m.x0_mm + (m.nx - 1) * m.dx_mm + 0.5 * m.dx_mm;
  r.y_top = m.y0_mm + (m.ny - 1) * m.dy_mm + 0.5 * m.dy_mm;
  r.y_bottom = m.y0_mm - 0.5 * m.dy_mm;
  r.x_label = o.x_label.empty() ? "x (mm)" : o.x_label;
  r.y_label = o.y_label.empty() ? "y (mm)" : o.y_label;
  r.wafer = true;
  Expected<cv::Mat> img = render_heatmap(r, o);
  if (!img) return img.error();
  return encode_png(*img);
}

}  // namespace

Expected<std::vector<unsigned char>> heatmap_png(const MapSamples<double>& map, const HeatmapOptions& o) { return map_heatmap_png(map, o); }

Expected<std::vector<unsigned char>> heatmap_png(const MapSamples<float>& map, const HeatmapOptions& o) { return map_heatmap_png(map, o); }

Expected<std::vector<unsigned char>> image_heatmap_png(const ImageSamples& image, const HeatmapOptions& o) {
  if (image.width <= 0 || image.height <= 0) return invalid("image", "is empty");
  if (image.values.size() != static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height))
    return invalid("image", "pixel count does not match width x height");
  Raster r;
  r.cols = image.width;
  r.rows = image.height;
  r.value = [&image](int col, int row) {
    return static_cast<double>(image.values[static_cast<std::size_t>(row) * static_cast<std::size_t>(image.width) + static_cast<std::size_t>(col)]);
  };
  r.x_left = -0.5;
  r.x_right = image.width - 0.5;
  r.y_top = -0.5;
  r.y_bottom = image.height - 0.5;
  r.x_label = o.x_label.empty() ? "column (px)" : o.x_label;
  r.y_label = o.y_label.empty() ? "row (px)" : o.y_label;
  Expected<cv::Mat> img = render_heatmap(r, o);
  if (!img) return img.error();
  return encode_png(*img);
}

Expected<std::vector<unsigned char>> profile_png(const std::vector<PlotSeries>& series, const ProfilePlotOptions& o) {
  if (Status s = check_width(o.width_px, 300); !s) return s.error();
  if (o.height_px < 200 || o.height_px > 4000) return invalid("height_px", "must be between 200 and 4000");
  if (series.empty()) return invalid("series", "nothing to plot");
  if (series.size() > 8) return invalid("series", "at most 8 series per plot");
  if (o.ymin && !std::isfinite(*o.ymin)) return invalid("ymin", "must be finite");
  if (o.ymax && !std::isfinite(*o.ymax)) return invalid("ymax", "must be finite");
  if (o.ymin && o.ymax && !(*o.ymin < *o.ymax)) return invalid("ymin", "must be smaller than ymax");

  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  for (const PlotSeries& s : series)
    for (const auto& [x, y] : s.points) {
      if (!std::isfinite(x) || !std::isfinite(y)) continue;
      xlo = std::min(xlo, x);
      xhi = std::max(xhi, x);
      ylo = std::min(ylo, y);
      yhi = std::max(yhi, y);
    }
  if (!std::isfinite(xlo)) return invalid("series", "no finite point to plot");
  if (!(xhi > xlo)) {
    xlo -= 1;
    xhi += 1;
  }
  {
    const double pad = yhi > ylo ? 0.06 * (yhi - ylo) : std::max(std::abs(ylo) * 0.05, 1e-9);
    ylo -= pad;
    yhi += pad;
  }
  if (o.ymin) ylo = *o.ymin;
  if (o.ymax) yhi = *o.ymax;
  if (!(yhi > ylo)) yhi = ylo + 1.0;

  const double f = std::min(o.width_px / 900.0, o.height_px / 520.0);
  const Text tick{0.45 * f, 1}, label{0.55 * f, 1}, title{0.75 * f, 2}, legend{0.48 * f, 1};
  cv::Mat img(o.height_px, o.width_px, CV_8UC3, kWhite);
  const int left = cvRound(100 * f), right = cvRound(30 * f), top = cvRound(52 * f), bottom = cvRound(66 * f);
  const cv::Rect plot(left, top, o.width_px - left - right, o.height_px - top - bottom);
  const Axis ax{xlo, xhi, static_cast<double>(plot.x), static_cast<double>(plot.x + plot.width)};
  const Axis ay{yhi, ylo, static_cast<double>(plot.y), static_cast<double>(plot.y + plot.height)};

  // Grid lines with the ticks, then the data clipped to the plot area.
  y_ticks(img, ay, plot.x, tick, false, true, plot.x + plot.width);
  x_ticks(img, ax, plot.y + plot.height, tick, true, plot.y);
  if (ylo < 0 && yhi > 0)
    cv::line(img, sub(plot.x, ay.px(0)), sub(plot.x + plot.width, ay.px(0)), cv::Scalar(170, 170, 170), 1,
             cv::LINE_AA, kSub);

  static const std::array<cv::Scalar, 8> kColours{{{180, 119, 31},   // blue
                                                   {14, 127, 255},   // orange
                                                   {44, 160, 44},    // green
                                                   {40, 39, 214},    // red
                                                   {189, 103, 148},  // purple
                                                   {75, 86, 140},    // brown
                                                   {194, 119, 227},  // pink
                                                   {127, 127, 127}}};
  cv::Mat roi = img(plot);
  const int thick = std::max(1, cvRound(2 * f));
  for (std::size_t si = 0; si < series.size(); ++si) {
    std::vector<std::pair<double, double>> pts;
    for (const auto& p : series[si].points)
      if (std::isfinite(p.first) && std::isfinite(p.second)) pts.push_back(p);
    std::stable_sort(pts.begin(), pts.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    std::vector<double> gaps;
    for (std::size_t k = 1; k < pts.size(); ++k) gaps.push_back(pts[k].first - pts[k - 1].first);
    double median = 0;
    if (!gaps.empty()) {
      std::vector<double> g = gaps;
      std::nth_element(g.begin(), g.begin() + static_cast<std::ptrdiff_t>(g.size() / 2), g.end());
      median = g[g.size() / 2];
    }
    const cv::Scalar colour = kColours[si % kColours.size()];
    double dash_pos = 0;  // arc length along the dash pattern, px
    const double on = 10 * f, period = 16 * f;
    for (std::size_t k = 1; k < pts.size(); ++k) {
      if (median > 0 && gaps[k - 1] > 3 * median) {
        dash_pos = 0;
        continue;
      }
      const double x0 = ax.px(pts[k - 1].first) - plot.x, y0 = ay.px(pts[k - 1].second) - plot.y;
      const double x1 = ax.px(pts[k].first) - plot.x, y1 = ay.px(pts[k].second) - plot.y;
      if (!series[si].dashed) {
        cv::line(roi, sub(x0, y0), sub(x1, y1), colour, thick, cv::LINE_AA, kSub);
        continue;
      }
      const double len = std::hypot(x1 - x0, y1 - y0);
      double s = 0;
      while (s < len) {
        const double phase = std::fmod(dash_pos + s, period);
        const double run = phase < on ? std::min(on - phase, len - s) : std::min(period - phase, len - s);
        if (phase < on) {
          const double a = s / len, b = (s + run) / len;
          cv::line(roi, sub(x0 + a * (x1 - x0), y0 + a * (y1 - y0)), sub(x0 + b * (x1 - x0), y0 + b * (y1 - y0)),
                   colour, thick, cv::LINE_AA, kSub);
        }
        s += std::max(run, 1e-3);
      }
      dash_pos += len;
    }
    if (pts.size() == 1 || pts.size() <= 40)
      for (const auto& p : pts)
        cv::circle(roi, sub(ax.px(p.first) - plot.x, ay.px(p.second) - plot.y), cvRound(3 * f * kSubScale), colour,
                   cv::FILLED, cv::LINE_AA, kSub);
  }
  cv::rectangle(img, plot, kInk, 1);

  // Legend, top right inside the plot.
  int rows = 0, wmax = 0;
  for (const PlotSeries& s : series)
    if (!s.label.empty()) {
      ++rows;
      wmax = std::max(wmax, text_size(s.label, legend).width);
    }
  if (rows > 0) {
    const int line_h = cvRound(22 * f), sample = cvRound(34 * f), pad = cvRound(8 * f);
    const cv::Rect box(plot.x + plot.width - wmax - sample - 3 * pad, plot.y + pad, wmax + sample + 2 * pad,
                       rows * line_h + pad);
    cv::rectangle(img, box, kWhite, cv::FILLED);
    cv::rectangle(img, box, cv::Scalar(180, 180, 180), 1);
    int row = 0;
    for (std::size_t si = 0; si < series.size(); ++si) {
      if (series[si].label.empty()) continue;
      const double y = box.y + pad * 0.5 + (row + 0.5) * line_h;
      const cv::Scalar colour = kColours[si % kColours.size()];
      if (series[si].dashed) {
        for (double s = 0; s < sample; s += 16 * f)
          cv::line(img, sub(box.x + pad + s, y), sub(box.x + pad + std::min<double>(s + 10 * f, sample), y), colour,
                   thick, cv::LINE_AA, kSub);
      } else {
        cv::line(img, sub(box.x + pad, y), sub(box.x + pad + sample, y), colour, thick, cv::LINE_AA, kSub);
      }
      put(img, series[si].label, box.x + 2 * pad + sample, y, legend, Align::kLeft);
      ++row;
    }
  }

  put(img, o.title, 0.5 * o.width_px, 24 * f, title, Align::kCenter);
  put(img, o.x_label, plot.x + 0.5 * plot.width, o.height_px - 16 * f, label, Align::kCenter);
  put_vertical(img, o.y_label, 20 * f, plot.y + 0.5 * plot.height, label);
  return encode_png(img);
}

}  // namespace pmd
