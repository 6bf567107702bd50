// A measurement's processing beyond process_decoded, as free functions of
// their inputs: how a recipe is processed, a post's stress against its
// pre, and the judgement. Controller::run_processing only orders them,
// publishes their events and stores what they return.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include <nlohmann/json.hpp>

#include "controller/faults.hpp"
#include "controller/recipe.hpp"
#include "controller/store.hpp"
#include "pipeline/dies.hpp"
#include "pipeline/measure.hpp"
#include "pipeline/quality.hpp"
#include "pipeline/result_io.hpp"
#include "pipeline/stress.hpp"

namespace pmd::controller {

// How a recipe's wafers are processed (the decode options as well: the
// capture decodes with them while it runs).
ProcessOptions process_options(const Recipe& r);

// A metric within a limit (an unset bound always passes).
bool within(const Limit& l, double v);

// A metric as a record holds it: absent when not finite (NaN, a flat
// wafer's infinite radius).
std::optional<double> finite_or_none(double v);

// Why a post may not pair with its stored pre, or nothing: the pre fails
// the post recipe's quality limits, or its curvature has another
// resolution.
std::optional<FaultError> pre_pairing_refusal(const nlohmann::json& pre_summary, std::int64_t pre_id, const Recipe& post);

// A post's stress: its pre as stored in `pre_dir`, this measurement as
// computed (the same maps its files will hold), with the recipe's
// substrate and stress model. `extra` is the stress summary's block of
// ids and inputs; the record's stress values are the recipe's model's.
struct PostStress {
  StressStep step;
  nlohmann::json extra;
  std::optional<double> mean_mpa, x_center_mpa, y_center_mpa;
};
std::variant<PostStress, FaultError> post_stress(const std::filesystem::path& pre_dir, std::int64_t pre_id, std::int64_t id,
                                                 const Recipe& r, const ProcessOptions& o, const MeasurementResult& m);

// The judgement of a measurement by its recipe's limits (stress, bow,
// warp, and per die: "pass", "fail" or "none" when nothing was judged),
// with the die table of a post whose recipe has dies: each die judged by
// the die limits, a die with too little data "no_data", neither passed
// nor guessed (docs/recipes.md "Dies"). `dies_json` is the summary's
// "dies" block (null without dies).
struct JudgedMeasurement {
  Judgement judgement = Judgement::kNone;
  std::vector<DieResult> dies;
  std::vector<std::string> verdicts;
  nlohmann::json dies_json;
};
std::variant<JudgedMeasurement, FaultError> judge_measurement(const Recipe& r, const MeasurementRecord& values, const PostStress* stress);

// What run_processing hands to the store: the summary's extra blocks, a
// sphere's verdict, a post's stress, the judgement and its dies.
struct ResultToStore {
  nlohmann::json extra;
  std::optional<SphereVerification> verdict;
  VerificationInputs verification;
  std::optional<PostStress> stress;
  JudgedMeasurement judgement;
};

}  // namespace pmd::controller
