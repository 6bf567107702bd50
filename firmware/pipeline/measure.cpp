#include "pipeline/measure.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <sstream>

#include "metrology/core/limits.hpp"
#include "metrology/reconstruction/uncertainty.hpp"

namespace pmd {

namespace {
double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string format_number(double v) {
  std::ostringstream os;
  os << std::setprecision(6) << v;
  return os.str();
}
}  // namespace

Status validate(const ProcessOptions& o) {
  if (!(o.diameter_mm > 0 && o.diameter_mm <= limits::kMaxDiameterMm))
    return invalid("diameter_mm", "must be > 0 and <= " + format_number(limits::kMaxDiameterMm) + " mm");
  if (!(o.grid_mm > 0) || !std::isfinite(o.grid_mm)) return invalid("grid_mm", "grid spacing must be > 0");
  if (o.grid_mm > 0.25 * o.diameter_mm) return invalid("grid_mm", "grid spacing is larger than a quarter of the wafer");
  // The node count, in double so that a tiny spacing cannot overflow it,
  // is bounded before the grid is built.
  const double side = Grid::centered_side(o.diameter_mm, o.grid_mm);
  if (!(side * side <= static_cast<double>(limits::kMaxGridNodes))) {
    // The largest odd side within the cap, and the spacing that gives it.
    const double max_side = 2.0 * std::floor(0.5 * (std::sqrt(static_cast<double>(limits::kMaxGridNodes)) - 1.0)) + 1.0;
    const double min_spacing = 0.5 * o.diameter_mm / (0.5 * (max_side - 1.0));
    return invalid("grid_mm", format_number(o.grid_mm) + " mm over " + format_number(o.diameter_mm) + " mm gives " +
                                  format_number(side) + " x " + format_number(side) + " nodes, above the limit of " +
                                  std::to_string(limits::kMaxGridNodes) + "; use at least " +
                                  format_number(min_spacing * (1.0 + 1e-6)) + " mm");
  }
  if (!(o.edge_exclusion_mm >= 0) || o.edge_exclusion_mm >= 0.5 * o.diameter_mm)
    return invalid("edge_exclusion_mm", "must be >= 0 and below the wafer radius");
  if (o.iterations < 1 || o.iterations > 100) return invalid("iterations", "must be 1..100");
  if (o.uncertainty_samples < 0 || o.uncertainty_samples > 64) return invalid("uncertainty_samples", "must be 0..64");
  if (o.uncertainty_coarsen < 1 || o.uncertainty_coarsen > 15 || o.uncertainty_coarsen % 2 == 0)
    return invalid("uncertainty_coarsen", "must be odd and 1..15");
  if (Status st = validate(o.decode); !st.ok()) return invalid("decode." + st.error().field, st.error().reason);
  PMD_TRY(validate(o.curvature));
  return Status::Ok();
}

namespace {

// The uncertainty maps of a reconstructed measurement (ProcessOptions::
// uncertainty_samples).
Status add_uncertainty(const DecodeResult& decoded, const CameraModel& camera, const ScreenModel& screen,
                       const ProcessOptions& o, const RcOptions& rc, IntegrationCache* cache, MeasurementResult& m) {
  SlopeSigma s = rc_slope_sigma({&decoded.u, &decoded.v}, {&decoded.sigma_u, &decoded.sigma_v}, camera, screen, m.height, m.slope_x);
  // The height uncertainty must integrate on the slopes' own mask (for the
  // cached factorization and for the same seed island); a node whose
  // stencil lost its sigma (not expected: a decoded pixel has one) takes
  // the largest sigma seen rather than leaving the mask.
  double worst_x = 0, worst_y = 0;
  for (std::size_t k = 0; k < s.sx.v.size(); ++k)
    if (std::isfinite(s.sx.v[k])) worst_x = std::max(worst_x, s.sx.v[k]), worst_y = std::max(worst_y, s.sy.v[k]);
  for (std::size_t k = 0; k < s.sx.v.size(); ++k) {
    const bool has = std::isfinite(m.slope_x.v[k]) && std::isfinite(m.slope_y.v[k]);
    if (has && !std::isfinite(s.sx.v[k])) s.sx.v[k] = worst_x, s.sy.v[k] = worst_y;
    if (!has) s.sx.v[k] = s.sy.v[k] = kNaN;
  }
  IntegrationOptions io;
  io.method = rc.integrator;
  io.seed_x_mm = rc.seed_x_mm;
  io.seed_y_mm = rc.seed_y_mm;
  io.islands = rc.islands;
  PMD_TRY_ASSIGN(m.height_sigma, height_sigma(s.sx, s.sy, io, cache, o.uncertainty_samples, o.uncertainty_coarsen));
  if (!o.screen_pose_sigma.empty()) {
    PMD_TRY_ASSIGN(m.calibration_terms, calibration_terms({&decoded.u, &decoded.v}, camera, screen, m.height, o.screen_pose_sigma, io,
                                                          cache, o.uncertainty_coarsen));
  }
  m.slope_x_sigma = std::move(s.sx);
  m.slope_y_sigma = std::move(s.sy);
  return Status::Ok();
}

Expected<MeasurementResult> process_decoded_unguarded(const DecodeResult& decoded, const CameraModel& camera,
                                                      const ScreenModel& screen, const ProcessOptions& o,
                                                      IntegrationCache* cache) {
  PMD_TRY(validate(o));
  MeasurementResult m;
  m.decode = decoded.stats;
  m.warnings = decoded.warnings;

  auto t0 = std::chrono::steady_clock::now();
  RcOptions rc = RcOptions::for_wafer(o.diameter_mm, o.grid_mm);
  rc.max_rounds = o.iterations;
  rc.tolerance_mm = o.tolerance_mm;
  rc.integrator = o.integrator;
  rc.seed_x_mm = o.seed_x_mm;
  rc.seed_y_mm = o.seed_y_mm;
  rc.seed_z_mm = o.seed_z_mm;
  rc.on_round = o.on_round;
  // One cache for the reconstruction and the height uncertainty, whose
  // solves reuse the reconstruction's factorization.
  IntegrationCache local_cache(2);
  if (!cache) cache = &local_cache;
  PMD_TRY_ASSIGN(RcResult r, reconstruct_rc({&decoded.u, &decoded.v}, camera, screen, rc, cache));
  m.reconstruct_s = seconds_since(t0);
  m.grid = rc.grid;
  m.height = std::move(r.height);
  m.slope_x = std::move(r.slope_x);
  m.slope_y = std::move(r.slope_y);
  m.rounds = std::move(r.rounds);
  m.converged = r.converged;
  m.integration = r.integration;
  if (m.integration.seed_moved) {
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "integration seed: no data at (%.3f, %.3f) mm; heights are anchored at (%.3f, %.3f) mm, the nearest "
                  "valid node of the largest island, at the seed height",
                  o.seed_x_mm, o.seed_y_mm, m.grid.x(m.integration.seed_i), m.grid.y(m.integration.seed_j));
    m.warnings.push_back(buf);
  }
  if (m.integration.islands_bridged > 0)
    m.warnings.push_back(std::to_string(m.integration.samples_bridged) + " grid nodes in " +
                         std::to_string(m.integration.islands_bridged) +
                         " island(s) not connected to the seed have heights bridged from the surrounding surface "
                         "(their piston is not measured; slopes and curvature are)");
  if (m.integration.samples_dropped > 0)
    m.warnings.push_back(std::to_string(m.integration.samples_dropped) + " grid nodes in " +
                         std::to_string(m.integration.islands - 1) +
                         " island(s) not connected to the seed were left without height");

  t0 = std::chrono::steady_clock::now();
  if (o.uncertainty_samples > 0 && decoded.sigma_u.size() == decoded.u.size() && decoded.sigma_v.size() == decoded.v.size())
    PMD_TRY(add_uncertainty(decoded, camera, screen, o, rc, cache, m));
  PMD_TRY_ASSIGN(m.curvature, curvature_from_slopes(m.slope_x, m.slope_y, o.curvature,
                                                    m.slope_x_sigma.v.empty() ? nullptr : &m.slope_x_sigma,
                                                    m.slope_y_sigma.v.empty() ? nullptr : &m.slope_y_sigma));
  // The shape metrics degrade with missing data; only a failure of the
  // machine (not of the data) fails the measurement: the maps stand.
  const Map analysed = apply_edge_exclusion(m.height, o.diameter_mm, o.edge_exclusion_mm);
  if (auto sphere = fit_sphere(analysed); sphere.ok()) {
    m.sphere = *sphere;
  } else if (sphere.error().code == ErrorCode::kDegenerate) {
    m.warnings.push_back("sphere fit not reported: " + sphere.error().message());
  } else {
    return sphere.error();
  }
  BowWarpOptions bw = o.bow_warp;
  bw.wafer_diameter_mm = o.diameter_mm;
  bw.edge_exclusion_mm = o.edge_exclusion_mm;
  if (auto b = bow_warp(m.height, bw); b.ok()) {
    m.bow_warp = std::move(*b);
    for (const std::string& line : m.bow_warp.substitutions) m.warnings.push_back(line);
  } else if (b.error().code == ErrorCode::kDegenerate) {
    m.bow_warp.bow_reference = BowReference::kNone;
    m.bow_warp.center_source = CenterSource::kNone;
    m.warnings.push_back("bow and warp not reported: " + b.error().message());
  } else {
    return b.error();
  }
  m.shape = shape_report(m.bow_warp, m.sphere);
  std::size_t inside = 0, valid = 0;
  const double r2 = 0.25 * o.diameter_mm * o.diameter_mm;
  for (int j = 0; j < m.grid.ny; ++j)
    for (int i = 0; i < m.grid.nx; ++i) {
      if (m.grid.x(i) * m.grid.x(i) + m.grid.y(j) * m.grid.y(j) > r2) continue;
      ++inside;
      if (m.height.valid(i, j)) ++valid;
    }
  m.valid_fraction = inside ? static_cast<double>(valid) / static_cast<double>(inside) : 0.0;
  m.quality = quality_figures(decoded, m);
  m.analyse_s = seconds_since(t0);
  return m;
}

}  // namespace

Expected<MeasurementResult> process_decoded(const DecodeResult& decoded, const CameraModel& camera,
                                            const ScreenModel& screen, const ProcessOptions& o,
                                            IntegrationCache* cache) {
  return catch_bad_alloc("grid", [&] { return process_decoded_unguarded(decoded, camera, screen, o, cache); });
}

Expected<DecodeResult> decode_frames(std::span<const CapturedFrame> frames, int bit_depth, const ScreenModel& screen,
                                     const DecodeOptions& options) {
  return require_decoded_pixels(decode(frames, bit_depth, screen.width_px, screen.height_px, options));
}

Expected<DecodeResult> require_decoded_pixels(Expected<DecodeResult> decoded) {
  if (decoded.ok() && decoded->stats.valid == 0) return Error{ErrorCode::kDegenerate, "frames", "no pixel decoded (no fringes seen)"};
  return decoded;
}

Expected<MeasurementResult> process_frames(std::span<const CapturedFrame> frames, int bit_depth,
                                           const CameraModel& camera, const ScreenModel& screen,
                                           const ProcessOptions& o, IntegrationCache* cache) {
  // Bad options are refused before the (costly) decode, not after it.
  PMD_TRY(validate(o));
  const auto t0 = std::chrono::steady_clock::now();
  PMD_TRY_ASSIGN(DecodeResult d, decode_frames(frames, bit_depth, screen, o.decode));
  const double decode_s = seconds_since(t0);
  PMD_TRY_ASSIGN(MeasurementResult m, process_decoded(d, camera, screen, o, cache));
  m.decode_s = decode_s;
  return m;
}

}  // namespace pmd
