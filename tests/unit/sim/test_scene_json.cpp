#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "json/model_json.hpp"
#include "sim/render.hpp"
#include "sim/scene.hpp"

namespace pmd::sim {
namespace {

using nlohmann::json;

json minimal() {
  return json::parse(R"({
    "wafer": {"diameter_mm": 300},
    "surface": {"type": "sphere", "radius_mm": 50000}
  })");
}

// The error's field for a scene that must be rejected.
std::string field_of(const json& j) {
  const auto s = scene_from_json(j);
  EXPECT_FALSE(s.ok()) << j.dump();
  return s.ok() ? std::string("(accepted)") : s.error().field;
}

TEST(SceneJson, MinimalSceneGetsTheDefaultRig) {
  const auto s = scene_from_json(minimal());
  ASSERT_TRUE(s.ok()) << s.error().message();
  const Scene d = default_scene(300);
  EXPECT_EQ(s->camera.K, d.camera.K);
  EXPECT_EQ(s->screen.t_sc, d.screen.t_sc);
  EXPECT_EQ(s->render.bit_depth, 12);
  EXPECT_NEAR(s->render.exposure * (s->sequence.mean + s->sequence.amp), 0.85, 1e-12);
  EXPECT_EQ(s->sequence.frames().size(), 48u);
  EXPECT_FALSE(s->rear.has_value());
  EXPECT_NEAR(s->surface->height(150, 0), 150.0 * 150.0 / (2 * 50000), 1e-6);
}

TEST(SceneJson, MissingKeysAreNamed) {
  json j = minimal();
  j.erase("wafer");
  EXPECT_EQ(field_of(j), "wafer");
  j = minimal();
  j["wafer"].erase("diameter_mm");
  EXPECT_EQ(field_of(j), "wafer.diameter_mm");
  j = minimal();
  j.erase("surface");
  EXPECT_EQ(field_of(j), "surface");
  j = minimal();
  j["surface"].erase("radius_mm");
  EXPECT_EQ(field_of(j), "surface.radius_mm");
  j = minimal();
  j["surface"] = json::parse(R"({"type": "sum", "terms": [{"type": "plane"}, {"type": "gaussian", "amplitude_mm": 0.001}]})");
  EXPECT_EQ(field_of(j), "surface.terms[1].sigma_mm");
  j = minimal();
  j["rear_reflection"] = json::parse(R"({"thickness_mm": 0.7, "refractive_index": 1.5})");
  EXPECT_EQ(field_of(j), "rear_reflection.m2_over_m1");
  j = minimal();
  j["camera"] = camera_to_json(default_scene(300).camera);
  j["camera"].erase("K");
  EXPECT_EQ(field_of(j), "camera.K");
}

TEST(SceneJson, WrongTypesAreNamed) {
  json j = minimal();
  j["render"] = {{"bit_depth", "12"}};
  EXPECT_EQ(field_of(j), "render.bit_depth");
  j = minimal();
  j["wafer"]["diameter_mm"] = "300";
  EXPECT_EQ(field_of(j), "wafer.diameter_mm");
  j = minimal();
  j["wafer"]["notch"] = 1;
  EXPECT_EQ(field_of(j), "wafer.notch");
  j = minimal();
  j["surface"] = json::parse(R"({"type": "polynomial", "terms": [[2, 0, 0.1], [1.5, 0, 0.1]]})");
  EXPECT_EQ(field_of(j), "surface.terms[1]");
  j = minimal();
  j["render"] = {{"seed", -3}};
  EXPECT_EQ(field_of(j), "render.seed");
  j = minimal();
  j["surface"] = 5;
  EXPECT_EQ(field_of(j), "surface");
  EXPECT_EQ(field_of(json::array()), "(top level)");
}

TEST(SceneJson, BadValuesAreNamed) {
  for (int bits : {0, 7, 9, 11, 14, 16}) {
    json j = minimal();
    j["render"] = {{"bit_depth", bits}};
    EXPECT_EQ(field_of(j), "render.bit_depth") << bits;
  }
  for (const char* key : {"read_noise_fs", "full_well_e", "blur_sigma_px", "dark_level_fs", "stage_level_fs"}) {
    json j = minimal();
    j["render"] = {{key, -0.01}};
    EXPECT_EQ(field_of(j), std::string("render.") + key);
  }
  json j = minimal();
  j["render"] = {{"exposure", 0}};
  EXPECT_EQ(field_of(j), "render.exposure");
  j = minimal();
  j["surface"]["type"] = "torus";
  EXPECT_EQ(field_of(j), "surface.type");
  j = minimal();
  j["surface"] = json::parse(R"({"type": "sum", "terms": [{"type": "plane"}, {"type": "wobble"}]})");
  EXPECT_EQ(field_of(j), "surface.terms[1].type");
  j = minimal();
  j["surface"]["radius_mm"] = 0;
  EXPECT_EQ(field_of(j), "surface.radius_mm");
  j = minimal();
  j["wafer"]["diameter_mm"] = -200;
  EXPECT_EQ(field_of(j), "wafer.diameter_mm");
  j = minimal();
  j["rear_reflection"] = {{"thickness_mm", 0.7}, {"refractive_index", 0.5}, {"m2_over_m1", 0.1}};
  EXPECT_EQ(field_of(j), "rear_reflection.refractive_index");
  j = minimal();
  j["sequence"] = {{"periods_u_px", {1000, 32}}};
  EXPECT_EQ(field_of(j), "sequence.periods_u_px");
  j = minimal();
  j["reflectance"] = 1.5;
  EXPECT_EQ(field_of(j), "reflectance");
  j = minimal();
  j["scattering"] = json::parse("[[0, 0, 1, 1], [2, 2, 1, 3]]");
  EXPECT_EQ(field_of(j), "scattering[1]");
  j = minimal();
  j["scattering"] = json::parse("[[0, 0, 1]]");
  EXPECT_EQ(field_of(j), "scattering[0]");
  j = minimal();
  j["format"] = "pmd-scene/9";
  EXPECT_EQ(field_of(j), "format");
  j = minimal();
  j["surface"] = json::parse(R"({"type": "map", "grid": {"x0_mm": 0, "y0_mm": 0, "dx_mm": 1, "dy_mm": 1, "nx": 3, "ny": 2}, "z_mm": [0, 0, 0]})");
  EXPECT_EQ(field_of(j), "surface.z_mm");
}

TEST(SceneJson, RoundTripsThroughSceneToJson) {
  Scene s = default_scene(200);
  s.surface = std::make_shared<Sum>(std::vector<SurfacePtr>{
      std::make_shared<Sphere>(-40000.0, 0.01, Eigen::Vector2d(1, 2)),
      std::make_shared<Gaussian>(0.002, 3.0, Eigen::Vector2d(10, -20))});
  s.rear = RearReflection{0.725, 3.5, 0.05};
  s.render.seed = 0xFFFFFFFFFFFFFFF0ULL;
  s.render.read_noise_fs = 0.002;
  s.scattering = {{-5.0, -5.0, 5.0, 6.0}};
  const json j = scene_to_json(s);
  const auto back = scene_from_json(j);
  ASSERT_TRUE(back.ok()) << back.error().message();
  EXPECT_EQ(scene_to_json(*back), j);
  EXPECT_EQ(back->render.seed, s.render.seed);
  const json t = truth_to_json(s);
  EXPECT_EQ(t["surface"]["type"], "sum");
  EXPECT_EQ(t["wafer"]["diameter_mm"], 200.0);
  EXPECT_NEAR(t["nominal_z_mm"].get<double>(), s.surface->height(0, 0), 1e-15);
  EXPECT_EQ(t["rear_reflection"]["m2_over_m1"], 0.05);
  EXPECT_EQ(t["scattering"][0][3], 6.0);
}

TEST(SceneJson, CameraOnlyKeepsTheDefaultPanelInPlace) {
  Scene moved = default_scene(300);
  moved.camera.t_wc += Eigen::Vector3d(5, -3, 2);
  json j = minimal();
  j["camera"] = camera_to_json(moved.camera);
  const auto s = scene_from_json(j);
  ASSERT_TRUE(s.ok()) << s.error().message();
  const Scene d = default_scene(300);
  auto panel_corner_w = [](const Scene& sc) {
    return Eigen::Vector3d(sc.camera.R_wc.transpose() * (screen_point_camera(sc.screen, 100, 200) - sc.camera.t_wc));
  };
  EXPECT_LT((panel_corner_w(*s) - panel_corner_w(d)).norm(), 1e-9);
}

TEST(SceneJson, ExampleScenesLoadAndRender) {
  for (const char* name : {"wafer300_bow_bump.json", "wafer200_sphere.json"}) {
    const auto s = scene_from_file(std::string(PMD_SIM_SCENES_DIR) + "/" + name);
    ASSERT_TRUE(s.ok()) << name << ": " << s.error().message();
    const auto r = Renderer::create(*s);
    ASSERT_TRUE(r.ok()) << name;
    EXPECT_GT(r->lit_pixels(), 100000u) << name;
    // Both files describe the default rig (one spells it out, one omits it).
    const Scene d = default_scene(s->wafer.diameter_mm);
    EXPECT_LT((s->camera.K - d.camera.K).norm(), 1e-9) << name;
    EXPECT_LT((s->camera.R_wc - d.camera.R_wc).norm(), 1e-12) << name;
    EXPECT_LT((s->camera.t_wc - d.camera.t_wc).norm(), 1e-9) << name;
    EXPECT_LT((s->screen.R_sc - d.screen.R_sc).norm(), 1e-12) << name;
    EXPECT_LT((s->screen.t_sc - d.screen.t_sc).norm(), 1e-9) << name;
  }
  const auto missing = scene_from_file("/nonexistent/scene.json");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
}

}  // namespace
}  // namespace pmd::sim
