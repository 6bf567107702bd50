#include "hal/sim/sim_wafer.hpp"

#include <cmath>
#include <cstdlib>
#include <map>
#include <memory>
#include <mutex>
#include <string_view>
#include <tuple>

#include "metrology/analysis/stoney.hpp"
#include "sim/plate.hpp"
#include "sim/rng.hpp"
#include "sim/surface.hpp"

namespace pmd::hal::sim {

namespace {

bool strip_suffix(std::string& s, const std::string& suffix) {
  if (s.size() <= suffix.size() || s.compare(s.size() - suffix.size(), suffix.size(), suffix) != 0) return false;
  s.resize(s.size() - suffix.size());
  return true;
}

// Heights everywhere on the plate's grid (a HeightMap needs them): the
// nodes outside the disc, ring by ring, by linear extrapolation from their
// neighbours inside (the mean over the axes that have two), so the surface
// and its slope run on smoothly past the rim, where the wafer's image
// blurs into the stage anyway.
Map filled(Map m) {
  const Grid& g = m.grid;
  for (bool missing = true; missing;) {
    missing = false;
    Map next = m;
    bool progress = false;
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        if (std::isfinite(m(i, j))) continue;
        double sum = 0, near = 0;
        int n = 0, nn = 0;
        const int dirs[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
        for (const auto& d : dirs) {
          const int i1 = i + d[0], j1 = j + d[1], i2 = i + 2 * d[0], j2 = j + 2 * d[1];
          if (i1 < 0 || j1 < 0 || i1 >= g.nx || j1 >= g.ny || !std::isfinite(m(i1, j1))) continue;
          near += m(i1, j1);
          ++nn;
          if (i2 < 0 || j2 < 0 || i2 >= g.nx || j2 >= g.ny || !std::isfinite(m(i2, j2))) continue;
          sum += 2 * m(i1, j1) - m(i2, j2);
          ++n;
        }
        if (n > 0) {
          next(i, j) = sum / n;
        } else if (nn > 0) {
          next(i, j) = near / nn;
        } else {
          missing = true;
          continue;
        }
        progress = true;
      }
    m = std::move(next);
    if (!progress) break;
  }
  return m;
}

// The plate solver's post shape of a non-uniform film, on a 1 mm grid,
// once per (wafer, substrate, film): a post of the same id is the same
// wafer, and the solve takes seconds.
Expected<std::shared_ptr<const pmd::sim::HeightMap>> film_shape(const SimWafer& w, double youngs_pa, double poisson,
                                                                double ts_mm, double tf_mm) {
  using Key = std::tuple<double, double, int, double, double, double, double>;
  static std::mutex mu;
  static std::map<Key, std::shared_ptr<const pmd::sim::HeightMap>> cache;
  const Key key{w.diameter_mm, w.stress_mpa, static_cast<int>(w.film), youngs_pa, poisson, ts_mm, tf_mm};
  std::lock_guard lock(mu);
  if (auto it = cache.find(key); it != cache.end()) return it->second;
  pmd::sim::FilmPlate p;
  p.diameter_mm = w.diameter_mm;
  p.grid_mm = 1.0;
  p.youngs_pa = youngs_pa;
  p.poisson = poisson;
  p.substrate_thickness_mm = ts_mm;
  p.film_force = [&](double x, double y) { return sim_film_stress_mpa(w, x, y) * tf_mm; };  // MPa mm = N/mm
  PMD_TRY_ASSIGN(Map z, pmd::sim::solve_film_plate(p));
  // The solver's w has zero mean; the wafer rests on the support at its
  // centre (the reconstruction's seed: its height is known), so w(0, 0) = 0.
  z = filled(std::move(z));
  const double w0 = pmd::sim::HeightMap(z).eval(0.0, 0.0).z;
  for (double& v : z.v) v -= w0;
  auto shape = std::make_shared<const pmd::sim::HeightMap>(std::move(z));
  cache.emplace(key, shape);
  return shape;
}

}  // namespace

SimSubstrate sim_substrate(double diameter_mm) {
  SimSubstrate s;
  s.thickness_um = diameter_mm <= 200 ? 725 : 775;
  return s;
}

double sim_film_stress_mpa(const SimWafer& w, double x, double y) {
  const double D = w.diameter_mm, R = 0.5 * D;
  switch (w.film) {
    case SimFilm::kUniform: return w.stress_mpa;
    case SimFilm::kRadial: return w.stress_mpa * (1 + 0.5 * (x * x + y * y) / (R * R));
    case SimFilm::kGradient: return w.stress_mpa * (1 + 0.3 * x / R);
    case SimFilm::kHotSpot: {
      const double dx = x - 0.13 * D, dy = y + 0.1 * D, s = 0.067 * D;
      return w.stress_mpa * (1 + 0.5 * std::exp(-(dx * dx + dy * dy) / (2 * s * s)));
    }
  }
  return w.stress_mpa;
}

std::optional<SimWafer> parse_sim_wafer_id(const std::string& id) {
  if (id.rfind("sim-", 0) != 0) return std::nullopt;
  std::string rest = id.substr(4);
  SimWafer w;
  w.patterned = strip_suffix(rest, "-patterned");
  if (strip_suffix(rest, "-radial")) {
    w.film = SimFilm::kRadial;
  } else if (strip_suffix(rest, "-gradient")) {
    w.film = SimFilm::kGradient;
  } else if (strip_suffix(rest, "-hotspot")) {
    w.film = SimFilm::kHotSpot;
  }
  const auto dash = rest.find('-');
  if (dash == std::string::npos || dash == 0) return std::nullopt;
  char* end = nullptr;
  const std::string d = rest.substr(0, dash), s = rest.substr(dash + 1);
  w.diameter_mm = std::strtod(d.c_str(), &end);
  if (end == d.c_str() || *end != '\0') return std::nullopt;
  w.stress_mpa = std::strtod(s.c_str(), &end);
  if (s.empty() || end == s.c_str() || *end != '\0' || !std::isfinite(w.stress_mpa)) return std::nullopt;
  if (w.diameter_mm != 200 && w.diameter_mm != 300) return std::nullopt;
  return w;
}

Expected<pmd::sim::Scene> sim_wafer_scene(const SimWafer& w, SampleStage stage, const pmd::sim::Scene& rig,
                                          std::uint64_t capture) {
  using namespace pmd::sim;
  Scene s = rig;
  const Scene shape = default_scene(w.diameter_mm);
  s.wafer = shape.wafer;
  s.scattering.clear();
  s.rear.reset();
  // A bare wafer: a gentle anisotropic bow and a 2 um bump, like the demo's.
  Biconic bow;
  bow.radius_x_mm = -250000.0;
  bow.radius_y_mm = -400000.0;
  std::vector<SurfacePtr> terms{std::make_shared<Biconic>(bow),
                                std::make_shared<Gaussian>(0.002, 3.0, Eigen::Vector2d(w.diameter_mm * 0.13, -w.diameter_mm * 0.08))};
  const SimSubstrate sub = sim_substrate(w.diameter_mm);
  const double ts_mm = sub.thickness_um * 1e-3, tf_mm = sub.film_thickness_nm * 1e-6;
  if (stage != SampleStage::kPre && w.stress_mpa != 0 && w.film != SimFilm::kUniform) {
    PMD_TRY_ASSIGN(const double M, pmd::biaxial_modulus_pa(sub.material));
    PMD_TRY_ASSIGN(const double nu, pmd::poisson_ratio(sub.material));
    PMD_TRY_ASSIGN(auto plate, film_shape(w, M * (1 - nu), nu, ts_mm, tf_mm));
    terms.push_back(std::move(plate));
  } else if (stage != SampleStage::kPre && w.stress_mpa != 0) {
    PMD_TRY_ASSIGN(const double M, pmd::biaxial_modulus_pa(sub.material));
    // Stoney: sigma = M ts^2 / (6 tf R), tensile (sigma > 0) concave up (R > 0).
    const double R_mm = M * ts_mm * ts_mm / (6.0 * tf_mm * w.stress_mpa * 1e6);
    terms.push_back(std::make_shared<Sphere>(R_mm));
  }
  s.surface = std::make_shared<Sum>(std::move(terms));
  if (w.patterned) {
    // Eight 12 mm dies that scatter (no data), away from the centre.
    const double r = w.diameter_mm * 0.3, half = 6.0;
    for (int k = 0; k < 8; ++k) {
      const double a = k * 3.14159265358979323846 / 4.0;
      const double cx = r * std::cos(a), cy = r * std::sin(a);
      s.scattering.push_back({cx - half, cy - half, cx + half, cy + half});
    }
  }
  s.render.seed = rig.render.seed * 3 + static_cast<std::uint64_t>(stage) + 1;
  if (capture != 0) s.render.seed = pmd::sim::frame_seed(s.render.seed, capture);
  PMD_TRY(validate(s));
  return s;
}

Expected<pmd::sim::Scene> sim_sphere_scene(const ReferenceSphere& sphere, const pmd::sim::Scene& rig) {
  using namespace pmd::sim;
  Scene s = rig;
  s.wafer.diameter_mm = sphere.aperture_mm;
  s.wafer.notch = false;
  s.scattering.clear();
  s.rear.reset();
  s.surface = std::make_shared<Sphere>(sphere.radius_mm, sphere.apex_z_mm);
  s.render.seed = rig.render.seed * 3 + 7;
  PMD_TRY(validate(s));
  return s;
}

std::optional<pmd::sim::MirrorPose> parse_sim_mirror_id(const std::string& id) {
  constexpr std::string_view kPrefix = "sim-mirror-";
  if (id.rfind(kPrefix, 0) != 0) return std::nullopt;
  const std::string k = id.substr(kPrefix.size());
  const auto poses = pmd::sim::calibration_mirror_poses();
  if (k.empty() || k.size() > 2 || k.front() == '0' || k.find_first_not_of("0123456789") != std::string::npos) return std::nullopt;
  const std::size_t n = std::stoul(k);
  if (n < 1 || n > poses.size()) return std::nullopt;
  return poses[n - 1];
}

std::optional<int> parse_sim_board_id(const std::string& id) {
  constexpr std::string_view kPrefix = "sim-board-";
  if (id.rfind(kPrefix, 0) != 0) return std::nullopt;
  const std::string k = id.substr(kPrefix.size());
  if (k.empty() || k.size() > 2 || k.front() == '0' || k.find_first_not_of("0123456789") != std::string::npos) return std::nullopt;
  return std::stoi(k);
}

Expected<Image<std::uint16_t>> sim_board_image(int k, const pmd::sim::Scene& rig, std::uint64_t capture) {
  const auto poses = pmd::sim::calibration_board_poses(rig.camera);
  if (k < 1 || k > static_cast<int>(poses.size()))
    return invalid("wafer_id", "sim-board-" + std::to_string(k) + ": the simulated camera has board poses 1 .. " + std::to_string(poses.size()));
  const pmd::sim::PixelCornerRays rays(rig.camera);
  Image<std::uint16_t> img = pmd::sim::render_checkerboard(rays, pmd::sim::kCalibrationBoard, poses[static_cast<std::size_t>(k - 1)],
                                                           pmd::sim::frame_seed(rig.render.seed * 3 + 13 + static_cast<std::uint64_t>(k), capture));
  // Levels of 255 as counts at the camera's depth.
  const double scale = ((1 << rig.render.bit_depth) - 1) / 255.0;
  for (auto& v : img.data) v = static_cast<std::uint16_t>(std::lround(v * scale));
  return img;
}

Expected<pmd::sim::Scene> sim_mirror_scene(const pmd::sim::MirrorPose& pose, const pmd::sim::Scene& rig, std::uint64_t capture) {
  pmd::sim::Scene s = pmd::sim::mirror_scene(rig, pose);
  s.render.seed = rig.render.seed * 3 + 11;
  if (capture != 0) s.render.seed = pmd::sim::frame_seed(s.render.seed, capture);
  PMD_TRY(validate(s));
  return s;
}

}  // namespace pmd::hal::sim
