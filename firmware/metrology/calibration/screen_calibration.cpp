#include "metrology/calibration/screen_calibration.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

namespace pmd {

namespace {

std::string general(double v, int prec = 4) {
  std::ostringstream os;
  os.precision(prec);
  os << v;
  return os.str();
}

}  // namespace

const char* to_string(SagMethod m) { return m == SagMethod::kJoint ? "joint" : "alternating"; }

Expected<ScreenCalibration> calibrate_screen(const CameraModel& camera, const ScreenModel& panel,
                                             std::span<const PoseObservations> poses,
                                             const ScreenCalibrationOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  PMD_TRY(validate(camera, "camera"));
  {
    ScreenModel p = panel;
    p.R_sc.setIdentity();
    p.t_sc.setZero();
    PMD_TRY(validate(p, "screen"));
  }
  if (poses.empty()) return Error{ErrorCode::kDegenerate, "poses", "no mirror poses given"};
  for (const PoseObservations& p : poses)
    if (p.size() == 0) return Error{ErrorCode::kDegenerate, p.name, "no valid correspondences (NaN-only decode)"};
  std::vector<std::string> names;
  for (const PoseObservations& p : poses) names.push_back(p.name);

  ScreenCalibration out;
  out.camera = camera;
  ScreenModel screen = panel;
  std::vector<MirrorPlane> mirrors;
  if (o.initial_screen) {
    if (o.initial_mirrors.size() != poses.size())
      return invalid("initial_mirrors", "one initial mirror plane per pose");
    screen.R_sc = o.initial_screen->R_sc;
    screen.t_sc = o.initial_screen->t_sc;
    mirrors = o.initial_mirrors;
  } else {
    if (poses.size() < 3)
      return Error{ErrorCode::kDegenerate, names.front(),
                   "under-determined: " + std::to_string(poses.size()) +
                       " mirror pose(s); the screen pose needs at least 3 mirror poses with non-parallel normals "
                       "(with fewer, screen translation and mirror distance trade off, paper section 3, Fig. 3)"};
    std::vector<VirtualScreen> vs;
    for (const PoseObservations& p : poses) {
      PMD_TRY_ASSIGN(VirtualScreenEstimate e, estimate_virtual_screen(camera, panel, p));
      if (e.rms_px > 2.0)
        out.warnings.push_back(p.name + ": PnP of the virtual screen leaves " + general(e.rms_px, 3) +
                               " px RMS (a curved mirror or a bad decode?)");
      vs.push_back(e.pose);
      out.virtual_screens.push_back(e);
    }
    PMD_TRY_ASSIGN(ClosedFormResult cf, closed_form_screen_pose(vs, names, panel, o.closed_form));
    screen.R_sc = cf.R_sc;
    screen.t_sc = cf.t_sc;
    mirrors = cf.mirrors;
    for (const std::string& w : cf.warnings) out.warnings.push_back(w);
    out.closed_form = std::move(cf);
  }

  // Coarse to fine: the first adjustments (from the closed form, and the
  // first sag fit) run on every coarse_factor-th correspondence; the last
  // ones on all of them.
  std::vector<PoseObservations> coarse;
  if (o.coarse_factor > 1) {
    for (const PoseObservations& p : poses) {
      PoseObservations c;
      c.name = p.name;
      for (std::size_t i = 0; i < p.size(); i += static_cast<std::size_t>(o.coarse_factor)) {
        c.pixel.push_back(p.pixel[i]);
        c.uv.push_back(p.uv[i]);
      }
      if (c.size() < 200) {
        coarse.clear();
        break;
      }
      coarse.push_back(std::move(c));
    }
  }
  const std::span<const PoseObservations> first = coarse.empty() ? poses : std::span<const PoseObservations>(coarse);

  auto adjust = [&](std::span<const PoseObservations> data, const ScreenModel& s, const std::vector<MirrorPlane>& m,
                    int sag_degree) -> Expected<BundleResult> {
    BundleOptions bo = o.bundle;
    bo.sag_degree = sag_degree;
    bo.sag = o.sag;
    PMD_TRY_ASSIGN(BundleResult r, bundle_adjust(camera, s, m, data, bo));
    out.rounds.push_back(r.summary);
    if (r.summary.under_determined) {
      std::string msg = r.summary.message;
      if (poses.size() < 3)
        msg = "under-determined: " + std::to_string(poses.size()) +
              " mirror pose(s) cannot fix the screen pose (need >= 3 with non-parallel normals); " + msg;
      return Error{ErrorCode::kDegenerate, names.front(), msg};
    }
    if (!r.summary.converged)
      out.warnings.push_back("bundle adjustment round " + std::to_string(out.rounds.size()) +
                             " stopped before convergence: " + r.summary.message);
    return r;
  };
  auto increment_pv = [](const BundleResult& r) {
    double lo = 1e300, hi = -1e300;
    const SagGrid& g = *r.screen.sag;
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double inc = r.sag_basis->value(g.u0 + i * g.du, g.v0 + j * g.dv, r.sag_coefficients);
        lo = std::min(lo, inc);
        hi = std::max(hi, inc);
      }
    return hi - lo;
  };

  PMD_TRY_ASSIGN(BundleResult ba, adjust(first, screen, mirrors, 0));
  out.residuals_flat = ba.residuals;
  out.screen_flat = ba.screen;
  out.mirrors_flat = ba.mirrors;
  const bool sag = o.fit_sag && o.bundle.cost == BundleCost::kInverseRay;
  if (sag && o.sag_method == SagMethod::kJoint) {
    // Which sag the data support: the flat panel and every even degree up
    // to sag.degree, fitted jointly on the first data set, compared by the
    // Bayesian information criterion 2 cost / sigma^2 + k ln(m) with the
    // noise variance of the richest model. A sag the data do not demand is
    // not fitted: noise would otherwise shape it.
    std::vector<int> degrees;
    for (int d = 2; d < o.sag.degree; d += 2) degrees.push_back(d);
    degrees.push_back(o.sag.degree);
    if (!o.select_sag_degree) degrees = {o.sag.degree};
    std::vector<BundleResult> fits;
    for (int d : degrees) {
      PMD_TRY_ASSIGN(BundleResult r, adjust(first, ba.screen, ba.mirrors, d));
      fits.push_back(std::move(r));
    }
    const BundleResult& rich = fits.back();
    const double m = static_cast<double>(rich.summary.residuals);
    const double sigma2 =
        2.0 * rich.summary.final_cost / std::max(1.0, m - static_cast<double>(rich.summary.parameters));
    const double bic_flat = 2.0 * ba.summary.final_cost / sigma2;
    out.sag_models.push_back({0, 0, bic_flat});
    double best_bic = o.select_sag_degree ? bic_flat : std::numeric_limits<double>::infinity();
    int best = -1;
    for (std::size_t i = 0; i < fits.size(); ++i) {
      const double k = static_cast<double>(fits[i].sag_coefficients.size());
      const double bic = 2.0 * fits[i].summary.final_cost / sigma2 + k * std::log(m);
      out.sag_models.push_back({degrees[i], static_cast<int>(k), bic});
      if (bic < best_bic) {
        best_bic = bic;
        best = static_cast<int>(i);
      }
    }
    if (best < 0) {
      out.sag_degree = 0;
      out.warnings.push_back("screen sag not fitted: the residuals show no significant panel deformation");
      if (!coarse.empty()) {
        PMD_TRY_ASSIGN(ba, adjust(poses, ba.screen, ba.mirrors, 0));
      }
    } else {
      out.sag_degree = degrees[static_cast<std::size_t>(best)];
      ba = std::move(fits[static_cast<std::size_t>(best)]);
      out.sag_increment_pv_mm.push_back(increment_pv(ba));
      SagOptions so = o.sag;
      so.degree = out.sag_degree;
      for (int round = 0; round < std::max(1, o.sag_rounds); ++round) {
        if (coarse.empty() && round == 0) {
          // The selection already ran on all the data.
        } else {
          PMD_TRY_ASSIGN(ba, adjust(poses, ba.screen, ba.mirrors, out.sag_degree));
          out.sag_increment_pv_mm.push_back(increment_pv(ba));
        }
        PMD_TRY_ASSIGN(SagFit check, fit_sag_from_residuals(camera, ba.screen, ba.mirrors, poses, so));
        out.sag_check_pv_mm = check.increment_pv_mm;
        out.sag = std::move(check);
        if (out.sag_check_pv_mm < o.sag_tolerance_mm) break;
      }
    }
  } else if (sag) {
    for (int round = 0; round < o.sag_rounds; ++round) {
      PMD_TRY_ASSIGN(SagFit fit, fit_sag_from_residuals(camera, ba.screen, ba.mirrors, poses, o.sag));
      out.sag_increment_pv_mm.push_back(fit.increment_pv_mm);
      ScreenModel s = ba.screen;
      s.sag = fit.grid;
      out.sag = std::move(fit);
      PMD_TRY_ASSIGN(ba, adjust(poses, s, ba.mirrors, 0));
      if (out.sag_increment_pv_mm.back() < o.sag_tolerance_mm) break;
    }
  } else if (!coarse.empty()) {
    PMD_TRY_ASSIGN(ba, adjust(poses, ba.screen, ba.mirrors, 0));
  }

  // Refuse what the data do not determine well enough.
  const BundleUncertainty& U = ba.uncertainty;
  if (U.screen_translation_mm.maxCoeff() > o.max_translation_std_mm)
    return Error{ErrorCode::kDegenerate, "screen.t_sc_mm",
                 "poorly determined: 1-sigma " + general(U.screen_translation_mm.maxCoeff()) + " mm > " +
                     general(o.max_translation_std_mm) + " mm; add mirror poses with larger tilts"};
  if (U.screen_rotation_deg.maxCoeff() > o.max_rotation_std_deg)
    return Error{ErrorCode::kDegenerate, "screen.R_sc",
                 "poorly determined: 1-sigma " + general(U.screen_rotation_deg.maxCoeff()) + " deg > " +
                     general(o.max_rotation_std_deg) + " deg; add mirror poses with larger tilts"};
  for (std::size_t k = 0; k < poses.size(); ++k)
    if (U.mirror_normal_deg[k] > o.max_normal_std_deg)
      return Error{ErrorCode::kDegenerate, names[k],
                   "poorly determined mirror normal: 1-sigma " + general(U.mirror_normal_deg[k]) + " deg > " +
                       general(o.max_normal_std_deg) + " deg"};

  out.camera = ba.camera;
  out.screen = ba.screen;
  out.mirrors = ba.mirrors;
  out.bundle = std::move(ba);
  out.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace pmd
