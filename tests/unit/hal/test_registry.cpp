// Opening devices from a config: every bad input gets one message naming
// the field, and nothing is left open.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "hal/registry.hpp"

namespace pmd::hal {
namespace {

using nlohmann::json;

Error open_error(const json& config) {
  auto d = open_devices(config);
  EXPECT_FALSE(d.ok());
  return d.ok() ? Error{} : d.error();
}

TEST(Registry, UnknownBackendNamesTheFieldAndTheKnownOnes) {
  const Error e = open_error(json{{"camera", {{"backend", "genicam-magic"}}}});
  EXPECT_EQ(e.field, "hardware.camera.backend");
  EXPECT_NE(e.reason.find("unknown backend \"genicam-magic\""), std::string::npos) << e.reason;
  EXPECT_NE(e.reason.find("sim"), std::string::npos) << e.reason;
}

TEST(Registry, WrongTypeNamesTheField) {
  const Error e = open_error(json{{"camera", {{"backend", "sim"}, {"exposure_us", "fast"}}}});
  EXPECT_EQ(e.field, "hardware.camera.exposure_us") << e.message();
}

TEST(Registry, UnknownFieldAndSectionAreRefused) {
  EXPECT_EQ(open_error(json{{"camera", {{"backend", "sim"}, {"exposure", 100}}}}).field, "hardware.camera.exposure");
  EXPECT_EQ(open_error(json{{"camra", {{"backend", "sim"}}}}).field, "hardware.camra");
  EXPECT_EQ(open_error(json{{"camera", 3}}).field, "hardware.camera");
  EXPECT_EQ(open_error(json{{"camera", {{"trigger", true}}}}).field, "hardware.camera.backend");
}

TEST(Registry, BoundsAreCheckedBeforeAnythingIsAllocated) {
  EXPECT_EQ(open_error(json{{"camera", {{"backend", "sim"}, {"buffers", 100000}}}}).field, "hardware.camera.buffers");
  EXPECT_EQ(open_error(json{{"camera", {{"backend", "sim"}, {"roi", {0, 0, 1e9, 10}}}}}).field, "hardware.camera.roi");
  EXPECT_EQ(open_error(json{{"trigger", {{"backend", "sim"}, {"width_us", 0}}}}).field, "hardware.trigger.width_us");
}

TEST(Registry, SoftwareTriggerNeedsACamera) {
  const Error e = open_error(json{{"trigger", {{"backend", "camera-software"}}}});
  EXPECT_EQ(e.field, "hardware.trigger");
  EXPECT_NE(e.reason.find("needs a camera"), std::string::npos) << e.reason;
}

TEST(Registry, EveryKindHasTheSimBackend) {
  for (DeviceKind k : {DeviceKind::kDisplay, DeviceKind::kCamera, DeviceKind::kTrigger, DeviceKind::kStage}) {
    const auto names = backend_names(k);
    EXPECT_NE(std::find(names.begin(), names.end(), "sim"), names.end()) << to_string(k);
  }
}

}  // namespace
}  // namespace pmd::hal
