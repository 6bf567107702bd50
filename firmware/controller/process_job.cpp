#include "controller/process_job.hpp"

#include <chrono>
#include <map>
#include <system_error>

#include "dataset/files.hpp"
#include "dataset/images.hpp"
#include "json/json_fields.hpp"
#include "metrology/analysis/maps.hpp"
#include "pipeline/dies.hpp"
#include "pipeline/quality.hpp"
#include "pipeline/result_io.hpp"
#include "pipeline/stress.hpp"
#include "pipeline/study.hpp"
#include "pmd/protocol/crc32c.hpp"

namespace pmd::controller {
namespace {

namespace fs = std::filesystem;

std::int64_t unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The raw frames as a pmd-dataset/1 (docs/dataset-format.md)
// beside the maps, so that pmdd can reprocess them and `pmd-lab process`
// can read the result directory offline.
Dataset raw_frames_dataset(const CameraModel& camera, const ScreenModel& screen, const ProcessOptions& o, const Capture& c,
                           const std::vector<std::string>& files) {
  Dataset ds;
  ds.camera = camera;
  ds.screen = screen;
  ds.bit_depth = c.bit_depth;
  ds.wafer = WaferInfo{o.diameter_mm, o.seed_z_mm, o.seed_x_mm, o.seed_y_mm};
  for (std::size_t k = 0; k < c.shown.size(); ++k) ds.frames.push_back({c.shown[k], files[k]});
  return ds;
}

// A hard link when source and target share a file system (the frames of a
// reprocessing are those of its source, byte for byte), else a copy.
Status link_or_copy(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  fs::create_hard_link(from, to, ec);
  if (!ec) return Status::Ok();
  fs::copy_file(from, to, ec);
  if (ec) return Error{ec == std::errc::no_space_on_device ? ErrorCode::kNoSpace : ErrorCode::kIo, to.string(), ec.message()};
  return Status::Ok();
}

// Decode (the capture's own decode, or a stored dataset's frames), then
// reconstruct; the decoded screen coordinates (46 MB at 1920 x 1200) live
// only inside.
std::variant<MeasurementResult, FaultError> compute_maps(Job& job, const ProcessOptions& o, const ProcessingHooks& hooks) {
  std::optional<DecodeResult> decoded;
  if (job.frames_dataset) {
    hooks.progress(5, "load and decode frames");
    // A frame file's problem is the store's (503), one of the frames
    // themselves the decode's. Each frame is a checkpoint: its progress,
    // and an abort stops the decode there.
    DatasetDecodeStep failed = DatasetDecodeStep::kFrames;
    auto d = require_decoded_pixels(decode_dataset_frames(
        job.frames_dir, *job.frames_dataset, o.decode, failed, [&](std::size_t done, std::size_t total) {
          hooks.progress(5.0 + 75.0 * static_cast<double>(done) / static_cast<double>(total),
                         "load and decode frames " + std::to_string(done) + "/" + std::to_string(total));
          return !hooks.cancelled();
        }));
    if (!d.ok() && d.error().code == ErrorCode::kCancelled) return fault(hooks.abort_fault(), d.error());
    if (!d.ok()) return fault(failed == DatasetDecodeStep::kFrameFile ? Fault::kStoreCorrupt : or_out_of_memory(Fault::kDecodeFailed, d.error()), d.error());
    decoded = std::move(*d);
    hooks.progress(80, "reconstruct");
  } else {
    // Decoded while the capture ran (and the kept frames written).
    auto d = require_decoded_pixels(job.decode->finish());
    const Status kept = job.decode->kept();
    job.decode.reset();
    if (!kept.ok())
      return store_write_fault(kept.error());
    if (!d.ok()) return fault(or_out_of_memory(Fault::kDecodeFailed, d.error()), d.error());
    decoded = std::move(*d);
  }
  auto m = process_decoded(*decoded, job.camera, job.screen, o, job.cache);
  if (!m.ok() && m.error().code == ErrorCode::kCancelled) return fault(hooks.abort_fault(), m.error());
  if (!m.ok()) return fault(or_out_of_memory(Fault::kReconstructionFailed, m.error()), m.error());
  return std::move(*m);
}

// summary.json's blocks beside the maps: the measurement's identity, the
// processing options, its recipe, the quality verdict, the capture's
// retries and time.
nlohmann::json summary_extra(const Job& job, const ProcessOptions& o, const std::optional<QualityReport>& quality) {
  const Recipe& r = job.recipe;
  nlohmann::json extra{
      {"measurement",
       {{"id", job.id}, {"wafer_id", job.request.wafer_id}, {"lot", job.request.lot}, {"slot", job.request.slot},
        {"kind", to_string(job.kind)}, {"recipe", r.name}, {"recipe_version", job.recipe_version}, {"calibration", job.calibration_id},
        {"pre_id", job.pre_id ? nlohmann::json(*job.pre_id) : nlohmann::json(nullptr)},
        {"reprocessed_from", job.reprocessed_from ? nlohmann::json(*job.reprocessed_from) : nlohmann::json(nullptr)}}},
      {"options", processing_options_json(o, job.screen.sag.has_value())},
      {"recipe", recipe_to_json(r)},
      {"capture",
       {{"retries", job.capture.retries_used},
        {"resyncs", job.capture.resyncs},
        {"seconds", std::chrono::duration<double>(job.capture.capture_time).count()}}}};
  if (quality) extra["quality"] = quality_report_to_json(*quality);  // none for a capture, which has no maps to judge
  return extra;
}

// The reference sphere's verdict and what verification.json records of it.
std::optional<FaultError> verify_sphere(const Job& job, const ProcessOptions& o, const MeasurementResult& m,
                                                    ResultToStore& out) {
  auto v = verify_reference_sphere(apply_edge_exclusion(m.height, o.diameter_mm, o.edge_exclusion_mm), job.sphere->radius_mm,
                                   job.tolerance);
  if (!v.ok()) return fault(Fault::kReconstructionFailed, v.error());
  out.verdict = std::move(*v);
  VerificationInputs& vin = out.verification;
  vin.calibration_file = job.calibration_file;
  vin.calibration_sha256 = job.calibration_id;
  vin.screen_sag_compensation = job.screen.sag.has_value();
  vin.radius_mm = job.sphere->radius_mm;
  vin.diameter_mm = o.diameter_mm;
  vin.edge_exclusion_mm = o.edge_exclusion_mm;
  vin.tolerance = job.tolerance;
  vin.date = iso8601_utc(std::chrono::system_clock::now());
  return std::nullopt;
}

// A study's last member: the study over the earlier members' stored
// results and this one's (in `dir`, being written), into dir/study and
// the "study" block of this summary.json.
Status write_study(const Job& job, const MeasurementRecord& fin, Store& store, const fs::path& dir) {
  auto metrics_of = [](const MeasurementRecord& r) {
    return std::map<std::string, std::optional<double>>{
        {"stress_mean_mpa", r.stress_mean_mpa}, {"stress_x_center_mpa", r.stress_x_center_mpa}, {"stress_y_center_mpa", r.stress_y_center_mpa},
        {"bow_um", r.bow_um},                   {"warp_um", r.warp_um},                         {"radius_m", r.radius_m}};
  };
  std::vector<StudyMember> members;
  for (std::int64_t id : job.study_of) {
    PMD_TRY_ASSIGN(MeasurementRecord rec, store.get(id));
    members.push_back({id, store.result_dir(id), metrics_of(rec)});
  }
  members.push_back({job.id, dir, metrics_of(fin)});
  PMD_TRY_ASSIGN(const Study study, repeat_study(members));
  fs::create_directories(dir / "study");
  PMD_TRY(write_study_files(dir / "study", study, {{"wafer_id", job.request.wafer_id}, {"recipe", job.recipe.name}}));
  return add_to_summary(dir, "study", study_json(study));
}

}  // namespace

// A capture-only recipe's measurement (a calibration view): the decode
// that ran during the capture is finished for its counts, which say how
// much of the image the view covers, and nothing is reconstructed. A
// reprocessing with such a recipe has no capture to keep: refused here.
std::variant<ProcessedJob, FaultError> capture_only(Job& job, ProcessedJob p) {
  if (!job.decode) return fault(Fault::kRecipeInvalid, invalid("recipe.capture_only", "a capture-only recipe cannot reprocess stored frames"));
  auto d = job.decode->finish();
  const Status kept = job.decode->kept();
  job.decode.reset();
  if (!kept.ok()) return store_write_fault(kept.error());
  if (!d.ok() && is_out_of_memory(d.error())) return fault(Fault::kOutOfMemory, d.error());
  p.out.extra = summary_extra(job, p.options, std::nullopt);
  p.out.extra["capture_only"] = true;
  // A view without fringes (a board) decodes nothing: said, not a failure.
  if (d.ok()) {
    const DecodeStats& st = d->stats;
    p.out.extra["decode"] = {{"pixels", st.pixels},       {"valid", st.valid},
                             {"low_modulation", st.low_modulation}, {"clipped", st.clipped},
                             {"order_errors", st.order_errors},     {"eroded", st.eroded}};
    p.out.extra["warnings"] = d->warnings;
  } else {
    p.out.extra["decode"] = {{"pixels", 0}, {"valid", 0}, {"error", d.error().message()}};
  }
  p.record.finished_unix_ms = unix_ms();
  return p;
}

// The steps in order; each failure is the measurement's fault.
std::variant<ProcessedJob, FaultError> process_job(Job& job, Store& store, const ProcessingHooks& hooks) {
  if (hooks.cancelled()) return fault(Fault::kAbortedByOperator, Error{ErrorCode::kInvalidArgument, "processing", "aborted before processing"});
  hooks.progress(80, "decode and reconstruct");
  const Recipe& r = job.recipe;
  ProcessedJob p;
  ProcessOptions& o = p.options;
  o = process_options(r);
  o.screen_pose_sigma = job.screen_sigma;
  // A reference sphere's apex is where the integration is anchored: its
  // height over the support plane is known, as a wafer's support is.
  if (job.sphere) o.seed_z_mm = job.sphere->apex_z_mm;
  if (Status s = validate(o); !s.ok()) return fault(Fault::kRecipeInvalid, s.error());
  // Each RC round is a checkpoint: its progress, and an abort stops the
  // reconstruction there rather than after the last round.
  o.on_round = [&hooks, n = o.iterations](const RcRound& round) {
    hooks.progress(80.0 + 15.0 * round.round / n, "reconstruct, round " + std::to_string(round.round) + "/" + std::to_string(n));
    return !hooks.cancelled();
  };
  if (r.capture_only) return capture_only(job, std::move(p));
  if (job.frames_dataset) {
    // What the new result's dataset.json says of its (linked) frames.
    job.capture.bit_depth = job.frames_dataset->bit_depth;
    job.capture.shown.clear();
    for (const DatasetFrame& f : job.frames_dataset->frames) job.capture.shown.push_back(f.shown);
  }
  auto computed = compute_maps(job, o, hooks);
  o.on_round = nullptr;  // it refers to `hooks`, which the result outlives
  if (std::holds_alternative<FaultError>(computed)) return std::get<FaultError>(std::move(computed));
  p.maps = std::get<MeasurementResult>(std::move(computed));
  const MeasurementResult* m = &p.maps;
  // The gates before anything is stored: a result outside them is not a
  // result (docs/recipes.md "Quality gates").
  const QualityReport quality = judge_quality(m->quality, r.quality);
  if (!quality.passed())
    return fault(Fault::kQualityGate, Error{ErrorCode::kInvalidArgument, "measurement " + std::to_string(job.id) + " quality", quality.failures()});
  hooks.warnings(m->warnings);
  hooks.progress(95, "store");
  MeasurementRecord& fin = p.record;
  // The same numbers as summary.json's metrics (NaN and a flat wafer's
  // infinite radius are absent).
  fin.bow_um = finite_or_none(m->shape.bow_um);
  fin.warp_um = finite_or_none(m->shape.warp_um);
  fin.radius_m = finite_or_none(m->shape.radius_m);
  ResultToStore& out = p.out;
  out.extra = summary_extra(job, o, quality);
  // A post's stress, before anything is written.
  if (job.kind == MeasurementKind::kPost && job.pre_id) {
    auto st = post_stress(store.result_dir(*job.pre_id), *job.pre_id, job.id, r, o, *m);
    if (std::holds_alternative<FaultError>(st)) return std::get<FaultError>(std::move(st));
    out.stress = std::get<PostStress>(std::move(st));
    hooks.warnings(out.stress->step.warnings);
    fin.stress_mean_mpa = out.stress->mean_mpa;
    fin.stress_x_center_mpa = out.stress->x_center_mpa;
    fin.stress_y_center_mpa = out.stress->y_center_mpa;
  }
  auto judged = judge_measurement(r, fin, out.stress ? &*out.stress : nullptr);
  if (std::holds_alternative<FaultError>(judged)) return std::get<FaultError>(std::move(judged));
  out.judgement = std::get<JudgedMeasurement>(std::move(judged));
  if (!out.judgement.dies_json.is_null()) out.extra["dies"] = out.judgement.dies_json;
  // The stress maps' uncertainty beside the measurement's own, so that
  // GetSummary (which returns this summary) has it.
  if (out.stress && !out.stress->step.stress.u.empty()) out.extra["stress_uncertainty"] = stress_uncertainty_json(out.stress->step.stress);
  fin.judgement = out.judgement.judgement;
  // A verification: the sphere judged over the recipe's edge exclusion;
  // the verdict is the judgement.
  if (job.sphere) {
    if (auto e = verify_sphere(job, o, *m, out)) return std::move(*e);
    fin.judgement = out.verdict->passed() ? Judgement::kPass : Judgement::kFail;
  }
  fin.finished_unix_ms = unix_ms();
  return p;
}

// The result directory's files (finish_measurement writes them into a
// temporary that becomes the result whole): the maps or the verification,
// the kept raw frames as a dataset, a post's stress and dies, a study.
Status write_job_result(const Job& job, const ProcessedJob& p, Store& store, const fs::path& dir) {
  const ProcessOptions& o = p.options;
  const MeasurementResult& m = p.maps;
  const ResultToStore& out = p.out;
  if (job.recipe.capture_only)
    PMD_TRY(write_text_atomic(dir / "summary.json", out.extra.dump(2) + "\n"));
  else if (out.verdict)
    PMD_TRY(write_verification_result(dir, m, out.extra, out.verification, *out.verdict));
  else
    PMD_TRY(write_measurement_files(dir, m, out.extra));
  if (job.recipe.keep_raw_frames) {
    fs::create_directories(dir / "frames");
    std::vector<std::string> files;
    for (std::size_t k = 0; k < job.capture.shown.size(); ++k) {
      files.push_back("frames/" + kept_frame_name(k));
      PMD_TRY(link_or_copy(job.frames_dataset ? job.frames_dir / job.frames_dataset->frames[k].file
                                              : job.spool.dir / kept_frame_name(k),
                           dir / files.back()));
    }
    PMD_TRY(write_text_atomic(dir / "dataset.json", dataset_to_json(raw_frames_dataset(job.camera, job.screen, o, job.capture, files)).dump(2) + "\n"));
  }
  if (out.stress) {
    const StressStep& st = out.stress->step;
    const JudgedMeasurement& j = out.judgement;
    fs::create_directories(dir / "stress");
    if (!j.dies.empty()) PMD_TRY(write_text_atomic(dir / "stress" / "dies.csv", die_table_csv(j.dies, j.verdicts)));
    std::vector<NamedMap> more = stress_step_maps(st);
    if (!j.dies.empty()) more.push_back({"die_stress", "MPa", die_stress_map(st.grid, j.dies)});
    PMD_TRY(write_stress_files(dir / "stress", st.grid, st.stress, st.height_change_mm, st.mean_curvature_change, st.summary,
                               out.stress->extra, more));
  }
  if (!job.study_of.empty()) PMD_TRY(write_study(job, p.record, store, dir));
  // Last: the size and CRC32C of every file above, as the API sends them.
  return write_result_file_list(dir, [](std::string_view bytes) { return protocol::crc32c(bytes); });
}

}  // namespace pmd::controller
