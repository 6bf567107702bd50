#include "controller/admission.hpp"

#include <cmath>
#include <set>
#include <system_error>

#include "controller/processing.hpp"
#include "dataset/dataset.hpp"
#include "json/json_fields.hpp"
#include "metrology/core/limits.hpp"
#include "pipeline/result_io.hpp"
#include "pipeline/study.hpp"

namespace pmd::controller {
namespace {

namespace fs = std::filesystem;

struct LoadedRecipe {
  Recipe recipe;
  int version = 0;
};

// A stored recipe version (unset: the latest), parsed and validated.
std::variant<LoadedRecipe, FaultError> load_recipe(Store& store, const std::string& name, std::optional<int> version) {
  auto stored = store.get_recipe(name, version);
  if (!stored.ok()) {
    Error e = stored.error();
    // A name the store refuses as a name (too long, a '/') names no recipe:
    // 402 like an unknown one, not a store that could not be read.
    if (e.code == ErrorCode::kInvalidArgument) return fault(Fault::kRecipeNotFound, invalid("recipe_name", e.reason));
    return fault(e.code == ErrorCode::kNotFound ? Fault::kRecipeNotFound : Fault::kStoreCorrupt, std::move(e));
  }
  auto doc = jf::parse_json_text(stored->json_text, "recipe " + name);
  if (!doc.ok()) return fault(Fault::kRecipeInvalid, doc.error());
  auto recipe = recipe_from_json(*doc);
  if (!recipe.ok()) return fault(Fault::kRecipeInvalid, recipe.error());
  return LoadedRecipe{std::move(*recipe), stored->version};
}

}  // namespace

JobOrFault start_job(Store& store, const hal::Simulation* simulation, const StartRequest& req) {
  auto refuse = [](Fault f, Error e) -> JobOrFault { return fault(f, std::move(e)); };
  if (Status st = validate_wafer_id(req.wafer_id); !st.ok()) return refuse(Fault::kWaferIdInvalid, st.error());
  if (Status st = validate_lot(req.lot); !st.ok()) return refuse(Fault::kLotOrSlotInvalid, st.error());
  if (Status st = validate_slot(req.slot); !st.ok()) return refuse(Fault::kLotOrSlotInvalid, st.error());
  auto job = std::make_unique<Job>();
  job->request = req;
  std::string name = req.recipe;
  if (name.empty()) {
    const auto diameter = simulation != nullptr ? simulation->wafer_diameter_mm(req.wafer_id) : std::nullopt;
    if (!diameter) return refuse(Fault::kRecipeNotFound, invalid("recipe", "no recipe given"));
    name = default_sim_recipe(*diameter).name;
  }
  auto loaded = load_recipe(store, name, req.recipe_version);
  if (auto* e = std::get_if<FaultError>(&loaded)) return std::move(*e);
  job->recipe = std::move(std::get<LoadedRecipe>(loaded).recipe);
  job->recipe_version = std::get<LoadedRecipe>(loaded).version;
  job->kind = req.kind.value_or(job->recipe.kind);
  if (job->recipe.capture_only && job->kind != MeasurementKind::kSingle)
    return refuse(Fault::kRecipeInvalid, invalid("kind", "recipe '" + job->recipe.name + "' is capture_only: its captures are single "
                                                         "measurements, not a " + std::string(to_string(job->kind))));
  if (job->recipe.capture_only && !req.study_of.empty())
    return refuse(Fault::kRecipeInvalid, invalid("study_of", "recipe '" + job->recipe.name + "' is capture_only: a capture is not a study's member"));
  if (job->kind == MeasurementKind::kPost) {
    auto pre = store.latest_pre(req.wafer_id);
    if (!pre.ok()) return refuse(Fault::kStoreCorrupt, pre.error());
    if (!*pre) return refuse(Fault::kNoPreMeasurement, invalid("wafer_id", "no pre measurement of \"" + req.wafer_id + "\" is stored"));
    job->pre_id = (*pre)->id;
    // Refused before the capture, not after it; the worker checks again
    // with the pre as it reads it.
    auto summary = read_summary(store.result_dir(*job->pre_id));
    if (!summary.ok()) return refuse(Fault::kNoPreMeasurement, summary.error());
    if (auto e = pre_pairing_refusal(*summary, *job->pre_id, job->recipe)) return std::move(*e);
  }
  if (!req.study_of.empty()) {
    if (auto e = study_refusal(store, req.study_of, req.wafer_id, job->kind, job->recipe.name, job->recipe_version)) {
      return std::move(*e);
    }
    job->study_of = req.study_of;
  }
  return job;
}

std::optional<FaultError> study_refusal(Store& store, const std::vector<std::int64_t>& ids, const std::string& wafer_id, MeasurementKind kind,
                                        const std::string& recipe, int recipe_version) {
  auto refuse = [](const std::string& reason) { return fault(Fault::kStudyInvalid, invalid("study_of", reason)); };
  const int count = static_cast<int>(ids.size()) + 1;
  if (count < kMinStudyCount || count > kMaxStudyCount)
    return refuse("a study has " + std::to_string(kMinStudyCount) + " .. " + std::to_string(kMaxStudyCount) + " members, this one " +
                  std::to_string(count));
  std::set<std::int64_t> seen;
  for (std::int64_t id : ids) {
    if (!seen.insert(id).second) return refuse("measurement " + std::to_string(id) + " is named twice");
    auto rec = store.get(id);
    if (!rec.ok()) return refuse("measurement " + std::to_string(id) + ": " + rec.error().message());
    if (rec->state != RecordState::kDone) return refuse("measurement " + std::to_string(id) + " is " + to_string(rec->state) + ", not done");
    // One recipe version: the same grid, resolution and analysis for every member.
    if (rec->wafer_id != wafer_id || rec->kind != kind || rec->recipe_name != recipe || rec->recipe_version != recipe_version)
      return refuse("measurement " + std::to_string(id) + " is a " + to_string(rec->kind) + " of wafer '" + rec->wafer_id + "' with recipe '" +
                    rec->recipe_name + "' v" + std::to_string(rec->recipe_version) + ", not a " + to_string(kind) + " of '" + wafer_id + "' with '" +
                    recipe + "' v" + std::to_string(recipe_version));
  }
  return std::nullopt;
}

JobOrFault verify_job(Store& store, const Calibrations& calibrations, const VerifyRequest& req) {
  auto refuse = [](Fault f, Error e) -> JobOrFault { return fault(f, std::move(e)); };
  // The request first: nothing is touched for a sphere out of range.
  if (Status s = validate_sphere_reference(req.radius_mm, req.tolerance); !s) {
    Error e = s.error();
    if (e.field == "nominal_radius_mm") e.field = "radius_mm";
    return refuse(Fault::kReferenceInvalid, e);
  }
  if (!std::isfinite(req.aperture_mm) || req.aperture_mm < 25 || req.aperture_mm > limits::kMaxDiameterMm)
    return refuse(Fault::kReferenceInvalid, invalid("aperture_mm", "must be 25 .. " + std::to_string(static_cast<int>(limits::kMaxDiameterMm)) + " mm"));
  if (std::abs(req.radius_mm) <= req.aperture_mm / 2)
    return refuse(Fault::kReferenceInvalid, invalid("radius_mm", "|radius| must exceed half the aperture (a sphere of that aperture)"));
  if (!std::isfinite(req.nominal_z_mm) || std::abs(req.nominal_z_mm) > 100)
    return refuse(Fault::kReferenceInvalid, invalid("nominal_z_mm", "must be within 100 mm of the support plane"));
  if (!std::isfinite(req.grid_mm) || req.grid_mm < 0)
    return refuse(Fault::kReferenceInvalid, invalid("grid_mm", "must be >= 0 (0: the recipe's)"));
  if (!std::isfinite(req.edge_exclusion_mm) || req.edge_exclusion_mm < 0 || req.edge_exclusion_mm > req.aperture_mm / 4)
    return refuse(Fault::kReferenceInvalid, invalid("edge_exclusion_mm", "must be 0 .. a quarter of the aperture (0: the recipe's)"));
  auto job = std::make_unique<Job>();
  job->request.wafer_id = kReferenceSphereWaferId;
  job->sphere = hal::ReferenceSphere{req.radius_mm, req.aperture_mm, req.nominal_z_mm};
  job->tolerance = req.tolerance;
  job->kind = MeasurementKind::kSingle;
  auto loaded = load_recipe(store, req.recipe.empty() ? default_sim_recipe(300).name : req.recipe, std::nullopt);
  if (auto* e = std::get_if<FaultError>(&loaded)) return std::move(*e);
  // The recipe's fringes and camera settings, the sphere's geometry; no
  // wafer limits (the verdict is the judgement) and no stress.
  job->recipe = std::move(std::get<LoadedRecipe>(loaded).recipe);
  job->recipe_version = std::get<LoadedRecipe>(loaded).version;
  Recipe& r = job->recipe;
  r.wafer_diameter_mm = req.aperture_mm;
  if (req.grid_mm > 0) r.grid_mm = req.grid_mm;
  if (req.edge_exclusion_mm > 0) r.edge_exclusion_mm = req.edge_exclusion_mm;
  r.edge_exclusion_mm = std::min(r.edge_exclusion_mm, r.wafer_diameter_mm / 4);
  r.kind = MeasurementKind::kSingle;
  r.stress_mpa = r.bow_um = r.warp_um = Limit{};
  if (Status s = validate(r, "reference"); !s) return refuse(Fault::kReferenceInvalid, s.error());
  if (req.calibration_id.empty()) return job;  // the active calibration's geometry, as of its admission
  // Another stored calibration than the active one: its geometry, checked
  // as an activation would check it.
  auto geometry = calibrations.stored_geometry(req.calibration_id);
  if (auto* e = std::get_if<FaultError>(&geometry)) return std::move(*e);
  job->use(std::get<MeasurementGeometry>(geometry));
  return job;
}

JobOrFault reprocess_job(Store& store, const ReprocessRequest& req) {
  auto refuse = [](Fault f, Error e) -> JobOrFault { return fault(f, std::move(e)); };
  const std::string what = "measurement " + std::to_string(req.id);
  auto src = store.get(req.id);
  if (!src.ok()) return refuse(src.error().code == ErrorCode::kNotFound ? Fault::kMeasurementNotFound : Fault::kStoreCorrupt, src.error());
  if (src->state != RecordState::kDone) return refuse(Fault::kNoRawFrames, invalid("id", what + " is " + to_string(src->state) + ": only a done measurement can be reprocessed"));
  auto job = std::make_unique<Job>();
  job->frames_dir = store.result_dir(req.id);
  std::error_code ec;
  if (!fs::exists(job->frames_dir / "dataset.json", ec))
    return refuse(Fault::kNoRawFrames, invalid("id", what + " kept no raw frames (its recipe's keep_raw_frames was false)"));
  auto ds = read_dataset(job->frames_dir);
  if (!ds.ok()) return refuse(Fault::kStoreCorrupt, ds.error());
  auto loaded = load_recipe(store, req.recipe.empty() ? src->recipe_name : req.recipe, req.recipe_version);
  if (auto* e = std::get_if<FaultError>(&loaded)) return std::move(*e);
  job->recipe = std::move(std::get<LoadedRecipe>(loaded).recipe);
  job->recipe_version = std::get<LoadedRecipe>(loaded).version;
  job->kind = src->kind;
  job->request.wafer_id = src->wafer_id;
  job->request.lot = src->lot;
  job->request.slot = src->slot;
  job->pre_id = src->pre_id;
  job->camera = ds->camera;
  job->screen = ds->screen;
  job->calibration_id = src->calibration_id;
  job->reprocessed_from = req.id;
  job->frames_dataset = std::move(*ds);
  if (job->pre_id) {
    auto pre = store.get(*job->pre_id);
    if (!pre.ok() || pre->state != RecordState::kDone)
      return refuse(Fault::kNoPreMeasurement, invalid("id", what + " is a post of pre " + std::to_string(*job->pre_id) + ", which is " +
                                                                (pre.ok() ? std::string(to_string(pre->state)) : std::string("missing")) + ": its stress cannot be computed again"));
  }
  return job;
}

Status put_builtin_recipes(Store& store) {
  for (double d : {200.0, 300.0}) {
    const Recipe r = default_sim_recipe(d);
    PMD_TRY(store.put_recipe(r.name, recipe_to_json(r).dump(2)));
  }
  return Status::Ok();
}

MeasurementRecord begin_record(const Job& job) {
  MeasurementRecord rec;
  rec.wafer_id = job.request.wafer_id;
  rec.lot = job.request.lot;
  rec.slot = job.request.slot;
  rec.kind = job.kind;
  rec.recipe_name = job.recipe.name;
  rec.recipe_version = job.recipe_version;
  rec.calibration_id = job.calibration_id;
  rec.pre_id = job.pre_id;
  rec.reprocessed_from = job.reprocessed_from;
  return rec;
}

}  // namespace pmd::controller
