// Edge coverage: how close to the boundary of the decoded
// data the maps of process_frames() reach, at the wafer edge and around
// holes in the data (scattering dies), and how accurate the nodes there are.
//
// A 300 mm wafer (bow 180/120 um) is rendered with 0.3 % read noise through
// the default rig with its camera rescaled to 0.5 and to 0.25 mm per pixel
// at the wafer centre, bare and patterned (6 x 6 mm scattering dies on a
// 15 mm pitch). For every grid node on decoded data the distance d to the
// nearest boundary pixel of the decoded data ("the last decoded pixel":
// a valid pixel with an invalid 4-neighbour), in the world, is computed
// from the traced truth; the tables give, per band of d, the fraction of
// nodes with height, slopes and mean curvature, and their errors against
// the analytic surface.
//
// Asserted (the target, and analytic truth):
//  * every node at d >= 1 mm + one camera pixel (the pixel's own world
//    footprint) has height, slopes and curvature;
//  * nodes near a boundary (d < 3 mm) meet the end-to-end height target
//    (RMS <= 50 nm after piston and tilt, the end-to-end target) and their slopes and
//    curvatures are no noisier than the one-sided fits allow: at most 3x
//    the interior RMS (a curvature fit is kept down to a quadrant of its
//    window, 2.9x the interior noise for window 5, docs/analysis.md; the
//    SLIH derivative stencils are bounded alike, docs/integration.md).
//
// The camera is cropped to the wafer's image. Under AddressSanitizer the
// wafer is 100 mm (same rig, same pixel scale) so the run stays short.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "metrology/analysis/curvature.hpp"
#include "metrology/geometry/rotation.hpp"
#include "metrology/core/mask.hpp"
#include "metrology/analysis/sphere.hpp"
#include "pipeline/measure.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"
#include "sim/surface.hpp"
#include "sim/trace.hpp"

namespace pmd {
namespace {

#if defined(__SANITIZE_ADDRESS__)
constexpr double kDiameter = 100.0;
#else
constexpr double kDiameter = 300.0;
#endif
constexpr double kGrid = 0.5;           // RC grid, mm (the default)
constexpr double kTargetMm = 1.0;       // valid to 1 mm + 1 px of the last decoded pixel
constexpr double kNearMm = 3.0;         // "near a boundary" for the accuracy checks
constexpr double kMaxD = 8.0;           // distances beyond this are "interior"
constexpr double kHeightRmsNm = 50.0;   // end-to-end target
constexpr double kOneSidedGain = 3.0;   // one-sided fits: 2.9x for a quadrant of window 5

// The default rig's camera with its focal length and image scaled by f
// (same pose, same field of view, f times the pixels).
CameraModel scaled_camera(const CameraModel& c, double f) {
  CameraModel s = c;
  s.width = static_cast<int>(std::lround(c.width * f));
  s.height = static_cast<int>(std::lround(c.height * f));
  s.K(0, 0) *= f;
  s.K(1, 1) *= f;
  s.K(0, 2) = (c.K(0, 2) + 0.5) * f - 0.5;
  s.K(1, 2) = (c.K(1, 2) + 0.5) * f - 0.5;
  return s;
}

// The same camera cropped to the wafer's image plus a margin of 16 px (the
// pixels kept see exactly what they saw), so a small wafer costs few pixels.
CameraModel crop_to_wafer(const sim::Scene& s, CameraModel c) {
  double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
  for (int k = 0; k < 720; ++k) {
    const double a = 2 * std::numbers::pi * k / 720, r = s.wafer.radius_mm();
    const double x = r * std::cos(a), y = r * std::sin(a);
    const Eigen::Vector2d p = project_world(c, Eigen::Vector3d(x, y, s.surface->height(x, y)));
    x0 = std::min(x0, p.x()), y0 = std::min(y0, p.y()), x1 = std::max(x1, p.x()), y1 = std::max(y1, p.y());
  }
  const int margin = 16;
  const int left = std::max(0, static_cast<int>(std::floor(x0)) - margin);
  const int top = std::max(0, static_cast<int>(std::floor(y0)) - margin);
  const int right = std::min(c.width - 1, static_cast<int>(std::ceil(x1)) + margin);
  const int bottom = std::min(c.height - 1, static_cast<int>(std::ceil(y1)) + margin);
  c.K(0, 2) -= left;
  c.K(1, 2) -= top;
  c.width = right - left + 1;
  c.height = bottom - top + 1;
  return c;
}

// World footprint of one camera pixel at the wafer centre: geometric mean
// of the distances to the next pixel along x and y.
double footprint_at_centre(const sim::Scene& s) {
  const Eigen::Vector2d p = project_world(s.camera, Eigen::Vector3d(0, 0, s.surface->height(0, 0)));
  auto at = [&](double dx, double dy) { return sim::trace_pixel(s, p + Eigen::Vector2d(dx, dy))->point_w; };
  const Eigen::Vector3d o = at(0, 0);
  return std::sqrt((at(1, 0) - o).head<2>().norm() * (at(0, 1) - o).head<2>().norm());
}

// The rig the data come from. kDefault: the simulator's own rig, its
// camera rescaled and cropped. kOther: a camera the product was not tuned
// on (the independent data: 960 x 600 px at 0.5 mm per pixel):
// 28 deg from the z axis instead of 25, 640 mm away instead of 700, rolled
// 2 deg about its axis (the image rows are not the wafer's), another
// principal point and distortion, a wider blur (1.0 px) and photon noise;
// the dies are 18 mm squares on a 20 mm pitch, 30 % of them dark, chosen
// at random, the edge dies too.
enum class Rig { kDefault, kOther };

CameraModel other_camera(const sim::Scene& s, double mm_per_px) {
  CameraModel c;
  c.width = 960;
  c.height = 600;
  const double alpha = deg2rad(28.0), dist = 640.0;
  const Eigen::Vector3d eye(dist * std::sin(alpha), 0.0, dist * std::cos(alpha)), target(12.0, 0.0, 0.0);
  const Eigen::Vector3d right = Eigen::AngleAxisd(deg2rad(2.0), (target - eye).normalized()) * Eigen::Vector3d::UnitY();
  c.R_wc = look_at_R(eye, target, right);
  c.t_wc = -c.R_wc * eye;
  c.dist = {-0.12, 0.03, 0.0, 0.0, 0.0};
  // The focal length that gives mm_per_px at the wafer centre (the
  // footprint is proportional to 1/f; two rounds settle the distortion).
  double f = 2000.0;
  for (int k = 0; k < 3; ++k) {
    c.K << f, 0, 0.5 * (c.width - 1) + 7.0, 0, f, 0.5 * (c.height - 1) - 5.0, 0, 0, 1;
    sim::Scene t = s;
    t.camera = c;
    f *= footprint_at_centre(t) / mm_per_px;
  }
  c.K << f, 0, 0.5 * (c.width - 1) + 7.0, 0, f, 0.5 * (c.height - 1) - 5.0, 0, 0, 1;
  return c;
}

sim::Scene make_scene(double mm_per_px, bool patterned, Rig rig = Rig::kDefault) {
  sim::Scene s = sim::default_scene(kDiameter);
  auto bow = std::make_shared<sim::Biconic>();
  bow->radius_x_mm = 60000.0;
  bow->radius_y_mm = 90000.0;
  s.surface = bow;
  s.render.read_noise_fs = 0.003;
  s.render.seed = patterned ? 82 : 81;
  if (rig == Rig::kOther) {
    s.camera = other_camera(s, mm_per_px);
    s.render.blur_sigma_px = 1.0;
    s.render.read_noise_fs = 0.0005;
    s.render.full_well_e = 10000.0;
    s.render.seed += 100;
  } else {
    s.camera = crop_to_wafer(s, scaled_camera(s.camera, footprint_at_centre(s) / mm_per_px));
  }
  if (patterned && rig == Rig::kOther) {
    const double pitch = 20.0, half = 9.0, R = 0.5 * kDiameter;
    std::uint64_t state = 12345;
    auto uniform = [&state] {
      state = state * 6364136223846793005ull + 1442695040888963407ull;
      return static_cast<double>(state >> 11) / 9007199254740992.0;
    };
    for (int a = -8; a <= 8; ++a)
      for (int b = -8; b <= 8; ++b) {
        const double cx = pitch * (a + 0.5), cy = pitch * (b + 0.5);
        const bool dark = uniform() < 0.3;
        if (!dark || std::hypot(cx, cy) > R) continue;
        s.scattering.push_back({cx - half, cy - half, cx + half, cy + half});
      }
  } else if (patterned) {
    // 6 x 6 mm dies centred on a 15 mm pitch offset by half a pitch, so the
    // wafer centre (the seed) lies in a street; only dies well inside the
    // wafer, so the edge and the holes stay apart.
    const double pitch = 15.0, half = 3.0, rmax = 0.5 * kDiameter - 12.0;
    for (int a = -12; a <= 12; ++a)
      for (int b = -12; b <= 12; ++b) {
        const double cx = pitch * (a + 0.5), cy = pitch * (b + 0.5);
        if (std::hypot(std::abs(cx) + half, std::abs(cy) + half) > rmax) continue;
        s.scattering.push_back({cx - half, cy - half, cx + half, cy + half});
      }
  }
  return s;
}

// Distance of (x, y) to the physical boundary: the wafer rim (notch
// ignored; callers skip its surroundings) or the nearest scattering patch.
struct Physical {
  double edge, hole;
};
Physical physical_distance(const sim::Scene& s, double x, double y) {
  Physical p{s.wafer.radius_mm() - std::hypot(x, y), INFINITY};
  for (const sim::ScatteringRegion& r : s.scattering) {
    const double dx = std::max({r.x_min_mm - x, 0.0, x - r.x_max_mm});
    const double dy = std::max({r.y_min_mm - y, 0.0, y - r.y_max_mm});
    p.hole = std::min(p.hole, std::hypot(dx, dy));
  }
  return p;
}

// World footprint of camera pixel (x, y) (1 <= x < W - 1, likewise y):
// the distance to its farthest 4-neighbour on the wafer, from the truth.
double pixel_footprint(const sim::TruthMaps& t, int x, int y) {
  double fp = 0;
  if (!std::isfinite(t.x(x, y))) return fp;
  const int nb[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
  for (const auto& n : nb) {
    const double xx = t.x(x + n[0], y + n[1]), yy = t.y(x + n[0], y + n[1]);
    if (std::isfinite(xx)) fp = std::max(fp, std::hypot(xx - t.x(x, y), yy - t.y(x, y)));
  }
  return fp;
}

// Boundary pixels of the decoded data: valid, with an invalid 4-neighbour.
struct BoundaryPoint {
  double x, y;        // world, mm (truth)
  double footprint;   // distance to its farthest valid 4-neighbour, mm
  bool hole;          // inside the wafer (a hole), not at its edge
};

std::vector<BoundaryPoint> boundary_of(const DecodeResult& d, const sim::TruthMaps& t) {
  std::vector<BoundaryPoint> out;
  const int W = d.u.width, H = d.u.height;
  auto ok = [&](int x, int y) { return x >= 0 && y >= 0 && x < W && y < H && std::isfinite(d.u(x, y)); };
  const int nb[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      if (!ok(x, y) || !std::isfinite(t.x(x, y))) continue;
      bool edge = false;
      double fp = 0;
      for (const auto& n : nb) {
        const int xx = x + n[0], yy = y + n[1];
        if (!ok(xx, yy)) {
          edge = true;
          continue;
        }
        fp = std::max(fp, std::hypot(t.x(xx, yy) - t.x(x, y), t.y(xx, yy) - t.y(x, y)));
      }
      if (!edge) continue;
      const double r = std::hypot(t.x(x, y), t.y(x, y));
      out.push_back({t.x(x, y), t.y(x, y), fp, r < 0.5 * kDiameter - 6.0});
    }
  return out;
}

// Nearest boundary point of every node, by buckets of kMaxD mm.
struct Nearest {
  double d = INFINITY;
  const BoundaryPoint* p = nullptr;
};

std::vector<Nearest> nearest_boundary(const Grid& g, const std::vector<BoundaryPoint>& pts) {
  const double cell = kMaxD, lo = -0.5 * kDiameter - 2 * cell;
  const int nc = static_cast<int>(std::ceil((kDiameter + 4 * cell) / cell));
  std::vector<std::vector<const BoundaryPoint*>> bucket(static_cast<std::size_t>(nc * nc));
  auto index = [&](double v) { return std::clamp(static_cast<int>(std::floor((v - lo) / cell)), 0, nc - 1); };
  for (const BoundaryPoint& p : pts)
    bucket[static_cast<std::size_t>(index(p.y) * nc + index(p.x))].push_back(&p);
  std::vector<Nearest> out(g.size());
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      Nearest& n = out[g.index(i, j)];
      const int cx = index(g.x(i)), cy = index(g.y(j));
      for (int by = std::max(0, cy - 1); by <= std::min(nc - 1, cy + 1); ++by)
        for (int bx = std::max(0, cx - 1); bx <= std::min(nc - 1, cx + 1); ++bx)
          for (const BoundaryPoint* p : bucket[static_cast<std::size_t>(by * nc + bx)]) {
            const double d = std::hypot(p->x - g.x(i), p->y - g.y(j));
            if (d < n.d) n = {d, p};
          }
    }
  return out;
}

struct Band {
  std::size_t nodes = 0, height = 0, slope = 0, curv = 0;
  double ss_h = 0, ss_s = 0, ss_c = 0;
  std::size_t n_h = 0, n_s = 0, n_c = 0;
};

struct Coverage {
  // Nodes at >= 1 mm + one camera pixel from the physical rim or die edge.
  std::size_t required = 0, missing_height = 0, missing_slope = 0, missing_curv = 0;
  // Nodes at >= 1 mm + one pixel from the last decoded pixel (the decoder's
  // own boundary, eroded and extended).
  std::size_t required_d = 0, missing_d = 0;
  std::size_t off_image = 0;  // wafer nodes the camera does not see
  std::size_t off_mirror = 0;  // valid decoded pixels that do not see the mirror
  double near_h_rms_nm = 0, near_s_rms_urad = 0, near_c_rms_per_m = 0;
  double far_s_rms_urad = 0, far_c_rms_per_m = 0;
  double median_footprint = 0;
};

Coverage measure(const char* name, double mm_per_px, bool patterned, Rig rig = Rig::kDefault) {
  const sim::Scene s = make_scene(mm_per_px, patterned, rig);
  auto r = sim::render(s);
  EXPECT_TRUE(r.ok());
  Coverage cov;
  if (!r.ok()) return cov;
  std::vector<CapturedFrame> frames;
  for (std::size_t i = 0; i < r->frames.size(); ++i) frames.push_back({r->frames[i], &r->images[i]});
  ProcessOptions o;
  o.diameter_mm = kDiameter;
  o.grid_mm = kGrid;
  o.seed_z_mm = s.surface->height(0, 0);
  auto d = decode(frames, s.render.bit_depth, s.screen.width_px, s.screen.height_px, o.decode);
  EXPECT_TRUE(d.ok());
  if (!d.ok()) return cov;
  auto m = process_decoded(*d, s.camera, s.screen, o);
  EXPECT_TRUE(m.ok()) << (m.ok() ? "" : m.error().message());
  if (!m.ok()) return cov;
  const sim::TruthMaps t = sim::trace_all(s);
  for (std::size_t p = 0; p < d->u.size(); ++p)
    if (d->reject.data[p] == 0 && !std::isfinite(t.u.data[p])) ++cov.off_mirror;
  const std::vector<BoundaryPoint> pts = boundary_of(*d, t);
  std::vector<double> fps;
  for (const BoundaryPoint& p : pts) fps.push_back(p.footprint);
  std::nth_element(fps.begin(), fps.begin() + static_cast<std::ptrdiff_t>(fps.size() / 2), fps.end());
  cov.median_footprint = fps.empty() ? 0 : fps[fps.size() / 2];

  const Grid& g = m->grid;
  const std::vector<Nearest> near = nearest_boundary(g, pts);
  // Height error with piston and tilt removed (the integration constant
  // and the stage tilt are not measured).
  Map herr(g);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i)
      if (m->height.valid(i, j)) herr(i, j) = m->height(i, j) - s.surface->height(g.x(i), g.y(j));
  auto plane = fit_plane(herr);
  EXPECT_TRUE(plane.ok());
  if (!plane.ok()) return cov;

  // Bands of 0.5 mm in d, for edge and holes apart; the last band is the interior.
  constexpr int kBands = static_cast<int>(kMaxD / 0.5) + 1;
  Band bands[2][kBands];
  Band near_all, far_all;
  // By physical distance to the rim or a die, 0.25 mm bands to 4 mm.
  constexpr int kPhys = 16;
  Band phys[2][kPhys];
  std::size_t reflective = 0, reflective_kept = 0, away = 0, away_kept = 0;
  double max_shift_px = 0;
  const double eps = 1e-3;  // for the true curvature by central differences of the gradient, mm
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x(i), y = g.y(j);
      if (!s.wafer.contains(x, y) || sim::scatters(s, x, y)) continue;
      const Physical ph = physical_distance(s, x, y);
      const bool near_notch = std::abs(x) < 5.0 && y < 0 && ph.edge < 5.0;
      const bool has_h = m->height.valid(i, j);
      if (std::hypot(x, y) <= 0.5 * kDiameter) {
        ++reflective;
        if (has_h) ++reflective_kept;
        if (ph.hole >= 3.0) {
          ++away;
          if (has_h) ++away_kept;
        }
      }
      if (has_h) {
        const Eigen::Vector2d a = project_world(s.camera, Eigen::Vector3d(x, y, o.seed_z_mm));
        const Eigen::Vector2d b = project_world(s.camera, Eigen::Vector3d(x, y, m->height(i, j)));
        max_shift_px = std::max(max_shift_px, (b - a).norm());
      }
      if (!near_notch) {
        const bool to_hole = ph.hole < ph.edge;
        const double dp = to_hole ? ph.hole : ph.edge;
        const Eigen::Vector2d at = project_world(s.camera, Eigen::Vector3d(x, y, s.surface->height(x, y)));
        const int qx = static_cast<int>(std::lround(at.x())), qy = static_cast<int>(std::lround(at.y()));
        if (qx < 1 || qy < 1 || qx + 1 >= d->u.width || qy + 1 >= d->u.height) {
          ++cov.off_image;
        } else if (dp >= kTargetMm + pixel_footprint(t, qx, qy)) {
          ++cov.required;
          if (!has_h) ++cov.missing_height;
          if (!(m->slope_x.valid(i, j) && m->slope_y.valid(i, j))) ++cov.missing_slope;
          if (!m->curvature.mean.valid(i, j)) ++cov.missing_curv;
        }
        if (dp < 0.25 * kPhys) {
          Band& q = phys[to_hole ? 1 : 0][static_cast<int>(dp / 0.25)];
          ++q.nodes;
          if (has_h) ++q.height;
          if (m->slope_x.valid(i, j) && m->slope_y.valid(i, j)) ++q.slope;
          if (m->curvature.mean.valid(i, j)) ++q.curv;
        }
      }
      // Only nodes that lie on decoded data (the pixel they image at is valid).
      const Eigen::Vector2d px = project_world(s.camera, Eigen::Vector3d(x, y, s.surface->height(x, y)));
      const int cx = static_cast<int>(std::lround(px.x())), cy = static_cast<int>(std::lround(px.y()));
      if (cx < 0 || cy < 0 || cx >= d->u.width || cy >= d->u.height || !std::isfinite(d->u(cx, cy))) continue;
      const Nearest& n = near[g.index(i, j)];
      const bool far = !(n.d < kMaxD);
      const int b = far ? kBands - 1 : std::min(kBands - 2, static_cast<int>(n.d / 0.5));
      const bool hole = n.p && n.p->hole;
      const bool hv = m->height.valid(i, j), sv = m->slope_x.valid(i, j) && m->slope_y.valid(i, j),
                 cv = m->curvature.mean.valid(i, j);
      const Eigen::Vector2d gt = s.surface->gradient(x, y);
      const Eigen::Vector2d gx1 = s.surface->gradient(x + eps, y), gx0 = s.surface->gradient(x - eps, y);
      const Eigen::Vector2d gy1 = s.surface->gradient(x, y + eps), gy0 = s.surface->gradient(x, y - eps);
      const PointCurvature pc = curvature_at(gt.x(), gt.y(), (gx1.x() - gx0.x()) / (2 * eps),
                                             0.25 * (gx1.y() - gx0.y() + gy1.x() - gy0.x()) / eps,
                                             (gy1.y() - gy0.y()) / (2 * eps));
      for (Band* band : {&bands[hole ? 1 : 0][b], far ? &far_all : (n.d < kNearMm ? &near_all : nullptr)}) {
        if (!band) continue;
        ++band->nodes;
        if (hv) {
          ++band->height;
          const double e = herr(i, j) - plane->at(x, y);
          band->ss_h += e * e;
          ++band->n_h;
        }
        if (sv) {
          ++band->slope;
          const double ex = m->slope_x(i, j) - gt.x(), ey = m->slope_y(i, j) - gt.y();
          band->ss_s += 0.5 * (ex * ex + ey * ey);
          ++band->n_s;
        }
        if (cv) {
          ++band->curv;
          const double e = m->curvature.mean(i, j) - pc.mean;
          band->ss_c += e * e;
          ++band->n_c;
        }
      }
      if (!far && !(n.d >= kTargetMm + n.p->footprint)) continue;
      ++cov.required_d;
      if (!hv || !sv || !cv) ++cov.missing_d;
    }
  auto rms = [](double ss, std::size_t n) { return n ? std::sqrt(ss / static_cast<double>(n)) : 0.0; };
  auto pct = [](std::size_t a, std::size_t b) { return b ? 100.0 * static_cast<double>(a) / static_cast<double>(b) : 0.0; };
  std::printf("\n%s: camera %d x %d, pixel footprint at the boundary %.3f mm (median), %zu boundary pixels, %zu dies\n",
              name, s.camera.width, s.camera.height, cov.median_footprint, pts.size(), s.scattering.size());
  for (int k = 0; k < (patterned ? 2 : 1); ++k) {
    std::printf("  %s: d = distance to the last decoded pixel\n", k ? "around holes" : "at the wafer edge");
    std::printf("  %-11s %7s %8s %8s %8s %10s %10s %12s\n", "d (mm)", "nodes", "height", "slope", "curv",
                "h rms nm", "s rms urad", "H rms 1/m");
    for (int b = 0; b < kBands; ++b) {
      const Band& q = bands[k][b];
      if (!q.nodes) continue;
      char label[32];
      if (b == kBands - 1)
        std::snprintf(label, sizeof label, ">= %.1f", kMaxD);
      else
        std::snprintf(label, sizeof label, "%.1f-%.1f", 0.5 * b, 0.5 * (b + 1));
      std::printf("  %-11s %7zu %7.1f%% %7.1f%% %7.1f%% %10.1f %10.2f %12.2e\n", label, q.nodes, pct(q.height, q.nodes),
                  pct(q.slope, q.nodes), pct(q.curv, q.nodes), 1e6 * rms(q.ss_h, q.n_h), 1e6 * rms(q.ss_s, q.n_s),
                  1e3 * rms(q.ss_c, q.n_c));
    }
  }
  for (int k = 0; k < (patterned ? 2 : 1); ++k) {
    std::printf("  %s: d = distance to the physical %s (notch surroundings left out)\n",
                k ? "around holes" : "at the wafer edge", k ? "die edge" : "rim");
    std::printf("  %-11s %7s %8s %8s %8s\n", "d (mm)", "nodes", "height", "slope", "curv");
    for (int b = 0; b < kPhys; ++b) {
      const Band& q = phys[k][b];
      if (!q.nodes) continue;
      char label[32];
      std::snprintf(label, sizeof label, "%.2f-%.2f", 0.25 * b, 0.25 * (b + 1));
      std::printf("  %-11s %7zu %7.1f%% %7.1f%% %7.1f%%\n", label, q.nodes, pct(q.height, q.nodes),
                  pct(q.slope, q.nodes), pct(q.curv, q.nodes));
    }
  }
  std::printf("  reflective nodes with height: %.2f %% (%.2f %% beyond 3 mm of a die)\n", pct(reflective_kept, reflective),
              pct(away_kept, away));
  std::printf("  largest move of a node's reprojection from the seed plane to the result: %.3f px\n", max_shift_px);
  cov.near_h_rms_nm = 1e6 * rms(near_all.ss_h, near_all.n_h);
  cov.near_s_rms_urad = 1e6 * rms(near_all.ss_s, near_all.n_s);
  cov.near_c_rms_per_m = 1e3 * rms(near_all.ss_c, near_all.n_c);
  cov.far_s_rms_urad = 1e6 * rms(far_all.ss_s, far_all.n_s);
  cov.far_c_rms_per_m = 1e3 * rms(far_all.ss_c, far_all.n_c);
  std::printf("  nodes at >= 1 mm + 1 px from the physical rim or a die: %zu, without height %zu, slopes %zu, "
              "curvature %zu (%zu wafer nodes off the image)\n",
              cov.required, cov.missing_height, cov.missing_slope, cov.missing_curv, cov.off_image);
  std::printf("  nodes at d >= 1 mm + 1 px from the last decoded pixel: %zu, without a map %zu\n", cov.required_d,
              cov.missing_d);
  std::printf("  decoded pixels: %zu extended, %zu valid without the mirror in view\n", d->stats.extended, cov.off_mirror);
  std::printf("  d < %.0f mm: height RMS %.1f nm, slope RMS %.2f urad, H RMS %.2e 1/m; interior (d >= %.0f mm): "
              "slope %.2f urad, H %.2e 1/m\n",
              kNearMm, cov.near_h_rms_nm, cov.near_s_rms_urad, cov.near_c_rms_per_m, kMaxD, cov.far_s_rms_urad,
              cov.far_c_rms_per_m);
  std::printf("  grid nodes of the aperture with height: %.2f %%\n", 100.0 * m->valid_fraction);
  return cov;
}

void check(const Coverage& c) {
  EXPECT_GT(c.required, 0u);
  EXPECT_EQ(c.missing_height, 0u);
  EXPECT_EQ(c.missing_slope, 0u);
  EXPECT_EQ(c.missing_curv, 0u);
  EXPECT_GT(c.required_d, 0u);
  EXPECT_EQ(c.missing_d, 0u);
  EXPECT_EQ(c.off_image, 0u);
  EXPECT_EQ(c.off_mirror, 0u);
  EXPECT_LE(c.near_h_rms_nm, kHeightRmsNm);
  EXPECT_LE(c.near_s_rms_urad, kOneSidedGain * c.far_s_rms_urad);
  EXPECT_LE(c.near_c_rms_per_m, kOneSidedGain * c.far_c_rms_per_m);
}

TEST(EdgeCoverage, Bare05mmPerPixel) { check(measure("bare, 0.5 mm/px", 0.5, false)); }
TEST(EdgeCoverage, Patterned05mmPerPixel) { check(measure("patterned, 0.5 mm/px", 0.5, true)); }
TEST(EdgeCoverage, Bare025mmPerPixel) { check(measure("bare, 0.25 mm/px", 0.25, false)); }
TEST(EdgeCoverage, Patterned025mmPerPixel) { check(measure("patterned, 0.25 mm/px", 0.25, true)); }
TEST(EdgeCoverage, OtherCameraBare05mmPerPixel) { check(measure("other camera, bare, 0.5 mm/px", 0.5, false, Rig::kOther)); }
TEST(EdgeCoverage, OtherCameraPatterned05mmPerPixel) {
  check(measure("other camera, 30 % of 18 mm dies dark, 0.5 mm/px", 0.5, true, Rig::kOther));
}

// Why the decoder erodes its mask: decoded without erosion, the pixels of
// the first rings inside the data boundary are biased by the lens blur
// (it mixes the dark stage or die into them), and the first ring outside
// the wafer even decodes (blur carries fringes onto the stage). Ring k =
// Chebyshev distance k to the nearest rejected pixel. Asserted: the first
// ring the default erosion keeps holds no stage pixel and its error RMS is
// at most sqrt(2) times the interior's (its bias is below the noise).
void rim_rings(double mm_per_px) {
  const sim::Scene s = make_scene(mm_per_px, true);
  auto r = sim::render(s);
  ASSERT_TRUE(r.ok());
  std::vector<CapturedFrame> frames;
  for (std::size_t i = 0; i < r->frames.size(); ++i) frames.push_back({r->frames[i], &r->images[i]});
  DecodeOptions raw;
  raw.erode_px = 0;
  auto d = decode(frames, s.render.bit_depth, s.screen.width_px, s.screen.height_px, raw);
  ASSERT_TRUE(d.ok());
  const sim::TruthMaps t = sim::trace_all(s);
  constexpr int kRings = 6;  // the last one is everything deeper
  Image<std::uint8_t> valid(d->u.width, d->u.height, 0);
  for (std::size_t p = 0; p < valid.size(); ++p) valid.data[p] = d->reject.data[p] == 0 ? 1 : 0;
  std::vector<Image<std::uint8_t>> eroded{valid};
  for (int k = 1; k < kRings; ++k) eroded.push_back(erode(valid, k, Border::kValid));
  double ss[kRings] = {}, worst[kRings] = {};
  std::size_t n[kRings] = {}, off_wafer[kRings] = {};
  for (std::size_t p = 0; p < valid.size(); ++p) {
    if (!valid.data[p]) continue;
    int k = 0;
    while (k + 1 < kRings && eroded[static_cast<std::size_t>(k + 1)].data[p]) ++k;
    if (!std::isfinite(t.u.data[p])) {
      ++off_wafer[k];
      continue;
    }
    const double eu = d->u.data[p] - t.u.data[p], ev = d->v.data[p] - t.v.data[p];
    ss[k] += 0.5 * (eu * eu + ev * ev);
    worst[k] = std::max(worst[k], std::max(std::abs(eu), std::abs(ev)));
    ++n[k];
  }
  std::printf("\npatterned, %.2f mm/px, decoded without erosion (screen px):\n  %-6s %9s %10s %10s %10s\n",
              mm_per_px, "ring", "pixels", "no mirror", "RMS err", "max err");
  double rms[kRings];
  for (int k = 0; k < kRings; ++k) {
    rms[k] = n[k] ? std::sqrt(ss[k] / static_cast<double>(n[k])) : 0.0;
    std::printf("  %-6s %9zu %10zu %10.4f %10.4f\n", (std::to_string(k + 1) + (k + 1 == kRings ? "+" : "")).c_str(),
                n[k], off_wafer[k], rms[k], worst[k]);
  }
  // The same frames decoded with the defaults: which raw rings the edge
  // extension gives back, and how accurate its fitted coordinates are.
  auto e = decode(frames, s.render.bit_depth, s.screen.width_px, s.screen.height_px, DecodeOptions{});
  ASSERT_TRUE(e.ok());
  double ess[kRings] = {}, eworst[kRings] = {};
  std::size_t en[kRings] = {}, eoff[kRings] = {}, ekept[kRings] = {};
  for (std::size_t p = 0; p < valid.size(); ++p) {
    if (!valid.data[p]) continue;
    int k = 0;
    while (k + 1 < kRings && eroded[static_cast<std::size_t>(k + 1)].data[p]) ++k;
    if (e->reject.data[p] != 0) continue;
    ++ekept[k];
    if (!std::isfinite(t.u.data[p])) {
      ++eoff[k];
      continue;
    }
    const double eu = e->u.data[p] - t.u.data[p], ev = e->v.data[p] - t.v.data[p];
    ess[k] += 0.5 * (eu * eu + ev * ev);
    eworst[k] = std::max(eworst[k], std::max(std::abs(eu), std::abs(ev)));
    ++en[k];
  }
  std::printf("  decoded with the defaults (erosion %d, extension %d): %zu pixels extended\n  %-6s %9s %10s %10s %10s\n",
              DecodeOptions{}.erode_px, DecodeOptions{}.extend_px, e->stats.extended, "ring", "kept", "no mirror",
              "RMS err", "max err");
  for (int k = 0; k < kRings; ++k)
    std::printf("  %-6s %9zu %10zu %10.4f %10.4f\n", (std::to_string(k + 1) + (k + 1 == kRings ? "+" : "")).c_str(),
                ekept[k], eoff[k], en[k] ? std::sqrt(ess[k] / static_cast<double>(en[k])) : 0.0, eworst[k]);
  const int first_kept = DecodeOptions{}.erode_px;  // ring erode_px + 1, index erode_px
  ASSERT_LT(first_kept, kRings - 1);
  for (int k = first_kept; k < kRings; ++k) EXPECT_EQ(off_wafer[k], 0u) << "ring " << k + 1;
  EXPECT_LE(rms[first_kept], std::sqrt(2.0) * rms[kRings - 1]);
  // The extension gives back the inner eroded rings (2 and 3), all but a
  // few of ring 2's pixels on the mirror, with fitted coordinates no worse
  // than a kept pixel's; it never extends onto the stage (ring 1).
  EXPECT_EQ(ekept[0], 0u);
  for (int k = first_kept - DecodeOptions{}.extend_px; k < first_kept; ++k) {
    EXPECT_GE(static_cast<double>(ekept[k]), 0.95 * static_cast<double>(n[k])) << "ring " << k + 1;
    EXPECT_EQ(eoff[k], 0u) << "ring " << k + 1;
    const double erms = en[k] ? std::sqrt(ess[k] / static_cast<double>(en[k])) : INFINITY;
    EXPECT_LE(erms, std::sqrt(2.0) * rms[kRings - 1]) << "ring " << k + 1;
  }
}

TEST(EdgeCoverage, DecodedRimRingsAndErosion05mmPerPixel) { rim_rings(0.5); }
TEST(EdgeCoverage, DecodedRimRingsAndErosion025mmPerPixel) { rim_rings(0.25); }

}  // namespace
}  // namespace pmd
