#include "dataset/dataset.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

#include "dataset/files.hpp"
#include "dataset/images.hpp"
#include "json/json_fields.hpp"
#include "json/model_json.hpp"
#include "dataset/paths.hpp"
#include "metrology/core/limits.hpp"

namespace pmd {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Prefixes a field with the file it came from: "DIR/dataset.json: camera.K".
Error in_file(const fs::path& file, Error e) {
  e.field = file.string() + ": " + e.field;
  return e;
}

Expected<DatasetFrame> frame_from_json(const json& j, const std::string& path) {
  DatasetFrame f;
  PMD_TRY_ASSIGN(f.file, jf::string(j, "file", path));
  PMD_TRY(check_inside_directory(f.file, jf::join(path, "file"), "dataset"));
  PMD_TRY_ASSIGN(std::string axis, jf::string(j, "axis", path));
  if (axis == "u") {
    f.shown.axis = Axis::kU;
  } else if (axis == "v") {
    f.shown.axis = Axis::kV;
  } else {
    return invalid(jf::join(path, "axis"), "must be \"u\" or \"v\", got \"" + axis + "\"");
  }
  PMD_TRY_ASSIGN(f.shown.period_px, jf::number(j, "period_px", path));
  if (!(f.shown.period_px >= limits::kMinPeriodPx && f.shown.period_px <= limits::kMaxPeriodPx))
    return invalid(jf::join(path, "period_px"), period_problem(f.shown.period_px));
  PMD_TRY_ASSIGN(f.shown.steps, jf::integer(j, "steps", path));
  if (f.shown.steps < 3)
    return invalid(jf::join(path, "steps"), "phase shifting needs at least 3 steps, got " + std::to_string(f.shown.steps));
  if (f.shown.steps > limits::kMaxSteps)
    return invalid(jf::join(path, "steps"), std::to_string(f.shown.steps) + " steps is above the limit of " +
                                                std::to_string(limits::kMaxSteps));
  PMD_TRY_ASSIGN(f.shown.step, jf::integer(j, "step", path));
  if (f.shown.step < 0 || f.shown.step >= f.shown.steps)
    return invalid(jf::join(path, "step"), "must be in 0.." + std::to_string(f.shown.steps - 1));
  PMD_TRY_ASSIGN(f.shown.mean, jf::number_or(j, "mean", path, 0.5));
  PMD_TRY_ASSIGN(f.shown.amp, jf::number_or(j, "amp", path, 0.45));
  return f;
}

Expected<WaferInfo> wafer_from_json(const json& j, const std::string& path) {
  WaferInfo w;
  PMD_TRY_ASSIGN(w.diameter_mm, jf::number(j, "diameter_mm", path));
  if (!(w.diameter_mm > 0 && w.diameter_mm <= limits::kMaxDiameterMm))
    return invalid(jf::join(path, "diameter_mm"), "must be > 0 and <= " + std::to_string(static_cast<int>(limits::kMaxDiameterMm)) + " mm");
  PMD_TRY_ASSIGN(w.nominal_z_mm, jf::number_or(j, "nominal_z_mm", path, 0.0));
  if (jf::optional_member(j, "seed_xy_mm")) {
    PMD_TRY_ASSIGN(std::vector<double> s, jf::numbers(j, "seed_xy_mm", path, 2));
    w.seed_x_mm = s[0];
    w.seed_y_mm = s[1];
  }
  return w;
}

Expected<Dataset> parse(const json& j, DatasetKind kind) {
  Dataset ds;
  PMD_TRY_ASSIGN(std::string format, jf::string(j, "format", ""));
  if (format != kDatasetFormat)
    return Error{ErrorCode::kFormat, "format", "must be \"" + std::string(kDatasetFormat) + "\", got \"" + format + "\""};
  const PoseRequirement pose = kind == DatasetKind::kMeasurement ? PoseRequirement::kRequired : PoseRequirement::kOptional;
  PMD_TRY_ASSIGN(const json* cam, jf::member(j, "camera", ""));
  PMD_TRY_ASSIGN(ds.camera, camera_from_json(*cam, "camera", pose));
  PMD_TRY_ASSIGN(ds.bit_depth, jf::integer(*cam, "bit_depth", "camera"));
  if (ds.bit_depth < 1 || ds.bit_depth > 16) return invalid("camera.bit_depth", "must be 1..16");
  PMD_TRY_ASSIGN(const json* scr, jf::member(j, "screen", ""));
  PMD_TRY_ASSIGN(ds.screen, screen_from_json(*scr, "screen", pose));
  if (const json* w = jf::optional_member(j, "wafer")) {
    PMD_TRY_ASSIGN(ds.wafer, wafer_from_json(*w, "wafer"));
  } else if (kind == DatasetKind::kMeasurement) {
    return Error{ErrorCode::kFormat, "wafer", "missing"};
  }
  PMD_TRY_ASSIGN(const json* frames, jf::member(j, "frames", ""));
  if (!frames->is_array() || frames->empty()) return Error{ErrorCode::kFormat, "frames", "must be a non-empty array"};
  if (frames->size() > limits::kMaxFrames)
    return invalid("frames", std::to_string(frames->size()) + " frames is above the limit of " +
                                 std::to_string(limits::kMaxFrames));
  // Every frame is width x height samples in memory at once (load_frames).
  const std::int64_t samples = static_cast<std::int64_t>(frames->size()) * ds.camera.width * ds.camera.height;
  if (samples > limits::kMaxFrameSamples)
    return invalid("frames", std::to_string(frames->size()) + " frames of " + std::to_string(ds.camera.width) + " x " +
                                 std::to_string(ds.camera.height) + " px are " + std::to_string(samples) +
                                 " samples, above the limit of " + std::to_string(limits::kMaxFrameSamples));
  ds.frames.reserve(frames->size());
  for (std::size_t i = 0; i < frames->size(); ++i) {
    PMD_TRY_ASSIGN(DatasetFrame f, frame_from_json((*frames)[i], jf::index("frames", i)));
    ds.frames.push_back(std::move(f));
  }
  // The coarsest period of each axis must cover the screen (absolute
  // coordinates); say which frame holds it.
  for (Axis axis : {Axis::kU, Axis::kV}) {
    std::size_t best = ds.frames.size();
    for (std::size_t i = 0; i < ds.frames.size(); ++i)
      if (ds.frames[i].shown.axis == axis && (best == ds.frames.size() || ds.frames[i].shown.period_px > ds.frames[best].shown.period_px))
        best = i;
    const std::string name(1, to_char(axis));
    if (best == ds.frames.size()) return invalid("frames", "no frames for axis " + name);
    const double extent = ds.screen.extent_px(to_char(axis));
    if (ds.frames[best].shown.period_px < extent) {
      std::ostringstream os;
      os << "coarsest " << name << " period " << ds.frames[best].shown.period_px << " px is shorter than the screen ("
         << extent << " px), so the phase cannot be absolute";
      return invalid(jf::index("frames", best) + ".period_px", os.str());
    }
  }
  if (const json* t = jf::optional_member(j, "truth")) ds.truth = *t;
  return ds;
}

Expected<Dataset> read_dataset_unguarded(const fs::path& dir, DatasetKind kind) {
  const fs::path file = dir / "dataset.json";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return Error{ErrorCode::kNotFound, dir.string(), "no such dataset directory"};
  PMD_TRY_ASSIGN(const json j, jf::read_json_file(file));
  if (!j.is_object()) return Error{ErrorCode::kFormat, file.string(), "must be a JSON object"};
  auto ds = parse(j, kind);
  if (!ds.ok()) return in_file(file, ds.error());
  return ds;
}

Expected<Image<std::uint16_t>> load_frame_unguarded(const fs::path& dir, const Dataset& ds, std::size_t i) {
  if (i >= ds.frames.size()) return invalid(jf::index("frames", i), "the dataset has " + std::to_string(ds.frames.size()) + " frames");
  const DatasetFrame& f = ds.frames[i];
  // A Dataset built in code has not been through parse(): check again.
  PMD_TRY(check_inside_directory(f.file, jf::index("frames", i) + ".file", "dataset"));
  const fs::path path = dir / f.file;
  // The PNG header is compared with the camera size before decoding, so
  // a frame cannot make us allocate more than the dataset declared.
  PMD_TRY_ASSIGN(Image<std::uint16_t> img, read_frame_png(path, ImageSize{ds.camera.width, ds.camera.height}));
  const int max_count = (1 << ds.bit_depth) - 1;
  const auto peak = *std::max_element(img.data.begin(), img.data.end());
  if (peak > max_count)
    return Error{ErrorCode::kFormat, path.string(),
                 "holds count " + std::to_string(peak) + ", above camera.bit_depth " + std::to_string(ds.bit_depth)};
  return img;
}

Expected<std::vector<Image<std::uint16_t>>> load_frames_unguarded(const fs::path& dir, const Dataset& ds) {
  std::vector<Image<std::uint16_t>> out;
  out.reserve(ds.frames.size());
  for (std::size_t i = 0; i < ds.frames.size(); ++i) {
    PMD_TRY_ASSIGN(Image<std::uint16_t> img, load_frame_unguarded(dir, ds, i));
    out.push_back(std::move(img));
  }
  return out;
}

// The frames read one at a time into a SequenceDecoder; `failed` says
// whether a frame file or the frames themselves stopped it.
Expected<DecodeResult> decode_dataset_frames_unguarded(const fs::path& dir, const Dataset& ds, const DecodeOptions& options,
                                                       DatasetDecodeStep& failed, const DatasetDecodeProgress& on_frame) {
  failed = DatasetDecodeStep::kFrames;
  std::vector<FringeFrame> plan;
  plan.reserve(ds.frames.size());
  for (const DatasetFrame& f : ds.frames) plan.push_back(f.shown);
  PMD_TRY_ASSIGN(SequenceDecoder d, SequenceDecoder::create(plan, ds.bit_depth, ds.screen.width_px, ds.screen.height_px, options));
  for (std::size_t i = 0; i < ds.frames.size(); ++i) {
    auto img = load_frame(dir, ds, i);
    if (!img.ok()) {
      failed = DatasetDecodeStep::kFrameFile;
      return img.error();
    }
    PMD_TRY(d.add(i, std::move(*img)));
    if (on_frame && !on_frame(i + 1, ds.frames.size()))
      return Error{ErrorCode::kCancelled, "frames", "stopped on request after frame " + std::to_string(i + 1) + " of " +
                                                        std::to_string(ds.frames.size())};
  }
  return d.finish();
}

}  // namespace

Expected<Dataset> dataset_from_json(const json& j, DatasetKind kind) {
  return catch_bad_alloc("dataset", [&]() -> Expected<Dataset> {
    if (!j.is_object()) return Error{ErrorCode::kFormat, "(top level)", "must be a JSON object"};
    return parse(j, kind);
  });
}

Expected<Dataset> read_dataset(const fs::path& dir, DatasetKind kind) {
  return catch_bad_alloc(dir, [&]() -> Expected<Dataset> { return read_dataset_unguarded(dir, kind); });
}

Expected<std::vector<Image<std::uint16_t>>> load_frames(const fs::path& dir, const Dataset& ds) {
  return catch_bad_alloc(dir, [&] { return load_frames_unguarded(dir, ds); });
}

Expected<Image<std::uint16_t>> load_frame(const fs::path& dir, const Dataset& ds, std::size_t i) {
  return catch_bad_alloc(dir, [&] { return load_frame_unguarded(dir, ds, i); });
}

Expected<DecodeResult> decode_dataset_frames(const fs::path& dir, const Dataset& ds, const DecodeOptions& options,
                                             DatasetDecodeStep& failed, const DatasetDecodeProgress& on_frame) {
  return catch_bad_alloc(dir, [&] { return decode_dataset_frames_unguarded(dir, ds, options, failed, on_frame); });
}

Expected<DecodeResult> decode_dataset_frames(const fs::path& dir, const Dataset& ds, const DecodeOptions& options) {
  DatasetDecodeStep failed = DatasetDecodeStep::kFrames;
  auto r = decode_dataset_frames(dir, ds, options, failed);
  if (!r.ok() && failed == DatasetDecodeStep::kFrames) {
    Error e = r.error();
    e.field = (dir / "dataset.json").string() + ": " + e.field;
    return e;
  }
  return r;
}

std::vector<CapturedFrame> captured_frames(const Dataset& ds, const std::vector<Image<std::uint16_t>>& images) {
  std::vector<CapturedFrame> out;
  for (std::size_t i = 0; i < ds.frames.size() && i < images.size(); ++i) out.push_back({ds.frames[i].shown, &images[i]});
  return out;
}

json dataset_to_json(const Dataset& ds) {
  json cam = camera_to_json(ds.camera);
  cam["bit_depth"] = ds.bit_depth;
  json frames = json::array();
  for (const DatasetFrame& f : ds.frames)
    frames.push_back({{"file", f.file},
                      {"axis", std::string(1, to_char(f.shown.axis))},
                      {"period_px", f.shown.period_px},
                      {"step", f.shown.step},
                      {"steps", f.shown.steps},
                      {"mean", f.shown.mean},
                      {"amp", f.shown.amp}});
  json out{{"format", kDatasetFormat}, {"camera", cam}, {"screen", screen_to_json(ds.screen)}, {"frames", frames},
           {"truth", ds.truth}};
  if (ds.wafer)
    out["wafer"] = {{"diameter_mm", ds.wafer->diameter_mm},
                    {"nominal_z_mm", ds.wafer->nominal_z_mm},
                    {"seed_xy_mm", json::array({ds.wafer->seed_x_mm, ds.wafer->seed_y_mm})}};
  return out;
}

std::string kept_frame_name(std::size_t k) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%03zu.png", k);
  return name;
}

std::string frame_file_name(const FringeFrame& f) {
  std::ostringstream os;
  os << "frames/" << to_char(f.axis) << "_T" << f.period_px << "_n" << f.step << ".png";
  return os.str();
}

Status write_dataset(const fs::path& dir, const Dataset& ds, const std::vector<Image<std::uint16_t>>& images) {
  if (images.size() != ds.frames.size()) return invalid("frames", "one image per frame is needed");
  return write_directory_atomic(dir, [&](const fs::path& tmp) -> Status {
    std::error_code ec;
    for (std::size_t i = 0; i < images.size(); ++i) {
      const fs::path p = tmp / ds.frames[i].file;
      fs::create_directories(p.parent_path(), ec);
      PMD_TRY(write_frame_png(p, images[i], ds.bit_depth));
    }
    return write_text_atomic(tmp / "dataset.json", dataset_to_json(ds).dump(2) + "\n");
  });
}

}  // namespace pmd
