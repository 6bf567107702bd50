// A simulated measurement: rig (camera + panel), wafer (outline + front
// surface), sensor and rendering settings, and the fringe sequence shown.
// Conventions (frames, units, signs) are those of DESIGN.md; the JSON form
// is documented in docs/simulator.md.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "base/status.hpp"
#include "metrology/fringe/pattern.hpp"
#include "metrology/geometry/camera.hpp"
#include "metrology/geometry/screen.hpp"
#include "sim/surface.hpp"

namespace pmd::sim {

// The wafer's physical outline in the world frame (centre at the origin).
// It reflects out to its physical edge; the edge exclusion is a metrology
// parameter carried in the scene and the truth, not used by the renderer.
struct WaferOutline {
  double diameter_mm = 300.0;
  bool notch = true;              // SEMI V-notch at -y
  double notch_depth_mm = 1.0;    // from the circle to the apex of the V
  double notch_angle_deg = 90.0;  // opening of the V
  double edge_exclusion_mm = 3.0;

  double radius_mm() const { return 0.5 * diameter_mm; }
  // On the wafer (the disc minus the notch)?
  bool contains(double x_mm, double y_mm) const;
  // Inside the quality area (contains() and at least edge_exclusion_mm from the rim)?
  bool in_quality_area(double x_mm, double y_mm) const;
};

// Parasitic reflection from a rear interface (paper section 6.3): a
// parallel layer of thickness h and refractive index n under the front
// surface; the second ray leaves the front surface displaced by
// 2 h tan(theta_t) in the plane of incidence, parallel to the primary
// reflection, with relative modulation M2/M1.
struct RearReflection {
  double thickness_mm = 0.775;
  double refractive_index = 1.5;
  double m2_over_m1 = 0.1;
};

// A patch of the front surface that scatters instead of reflecting (a
// patterned die, a rough mark): the camera sees no fringe there, only the
// diffuse level render.stage_level_fs, as on the stage. Axis-aligned in W.
struct ScatteringRegion {
  double x_min_mm = 0, y_min_mm = 0, x_max_mm = 0, y_max_mm = 0;
  bool contains(double x_mm, double y_mm) const {
    return x_mm >= x_min_mm && x_mm <= x_max_mm && y_mm >= y_min_mm && y_mm <= y_max_mm;
  }
};

// Sensor and image formation. "fs" = fraction of the camera's full scale.
struct RenderSettings {
  int bit_depth = 12;           // 8, 10 or 12: counts 0 .. 2^b - 1
  double exposure = 0.85 / 0.95;  // signal (fs) of panel luminance 1 seen at reflectance 1
  double dark_level_fs = 0.0;   // electronic offset added to every pixel
  double stage_level_fs = 0.0;  // diffuse signal of the stage around the wafer (0 = black)
  double blur_sigma_px = 0.8;   // Gaussian lens blur, camera pixels; 0 = off
  double read_noise_fs = 0.0;   // Gaussian read noise sigma; 0 = off
  double full_well_e = 0.0;     // electrons at full scale for photon noise; 0 = off
  double panel_gamma = 2.2;     // panel luminance = (code/255)^panel_gamma
  double precomp_gamma = 2.2;   // gamma the pattern generator pre-compensates
  std::uint64_t seed = 1;
};

struct Scene {
  CameraModel camera;
  ScreenModel screen;
  WaferOutline wafer;
  SurfacePtr surface;        // the wafer's front surface, z = h(x, y) in W
  double reflectance = 1.0;  // specular reflectance of the front surface (0..1)
  std::vector<ScatteringRegion> scattering;  // no specular reflection there
  RenderSettings render;
  std::optional<RearReflection> rear;
  FringeSequence sequence;
};

// Does the front surface scatter at (x, y) (inside a scattering region)?
bool scatters(const Scene& scene, double x_mm, double y_mm);

// Checks every field; errors name the JSON key path of the field.
Status validate(const Scene& scene);

// The rig of the paper's section 6.1 (panel 3840x2160 at 0.2451 mm, camera
// 1920x1200 at 5.86 um with a 16 mm lens), camera and panel on opposite
// sides of the z axis in the x-z plane; a flat wafer of the given diameter
// at z = 0. Numbers in docs/simulator.md.
Scene default_scene(double wafer_diameter_mm = 300.0);

// The scene JSON (docs/simulator.md). Absent camera/screen blocks give the
// default rig for the wafer's diameter; absent render keys their defaults
// (exposure: 85 % of full scale at mean + amp); absent sequence the
// default_sequence of the panel.
Expected<Scene> scene_from_json(const nlohmann::json& j);
Expected<Scene> scene_from_file(const std::string& path);
nlohmann::json scene_to_json(const Scene& scene);  // complete; scene_from_json reads it back

// The dataset's free-form "truth" block: surface, wafer outline, reflectance,
// render settings, rear reflection, and the surface height at the wafer
// centre (the dataset's wafer.nominal_z_mm).
nlohmann::json truth_to_json(const Scene& scene);

}  // namespace pmd::sim
