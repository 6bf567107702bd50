#include <atomic>

#include <nlohmann/json.hpp>

#include "hal/camera_software/backend.hpp"
#include "hal/config.hpp"
#include "json/json_fields.hpp"

namespace pmd::hal::camera_software {
namespace {

class SoftwareTrigger final : public Trigger {
 public:
  explicit SoftwareTrigger(Camera* camera) : camera_(camera) {}
  Status arm() override {
    armed_ = true;
    return Status::Ok();
  }
  Status fire() override {
    if (!armed_) return Error{ErrorCode::kInvalidArgument, "trigger camera-software", "fire before arm"};
    PMD_TRY(camera_->software_trigger());
    ++count_;  // counted only when the camera took the command
    return Status::Ok();
  }
  std::uint64_t count() const override { return count_; }
  Status disarm() override {
    armed_ = false;
    return Status::Ok();
  }

 private:
  Camera* camera_;  // owned by Devices, destroyed after this trigger
  bool armed_ = false;
  std::atomic<std::uint64_t> count_{0};
};

}  // namespace

void add_backends(Backends& b) {
  b.triggers["camera-software"] = [](const nlohmann::json& section, const std::string& path,
                                     OpenContext& ctx) -> Expected<std::unique_ptr<Trigger>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend"}));
    if (ctx.camera() == nullptr)
      return invalid(path, "the camera-software trigger needs a camera section (it fires the camera's TriggerSoftware)");
    return std::unique_ptr<Trigger>(std::make_unique<SoftwareTrigger>(ctx.camera()));
  };
}

}  // namespace pmd::hal::camera_software
