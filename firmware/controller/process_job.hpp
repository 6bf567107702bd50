// A measurement's processing, from its frames to the files of its result:
// decode (or the capture's own decode), reconstruction, the quality gates,
// a post's stress against its pre, the judgement, a reference sphere's
// verdict, and the result directory's layout. The controller schedules it
// on its worker, publishes what the hooks report and stores the outcome;
// the science is pipeline/'s and metrology/'s.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <variant>
#include <vector>

#include "controller/faults.hpp"
#include "controller/job.hpp"
#include "controller/processing.hpp"
#include "controller/store.hpp"
#include "pipeline/measure.hpp"

namespace pmd::controller {

// What the processing reports while it runs, and how it is stopped. Called
// on the worker's thread; each must return at once.
struct ProcessingHooks {
  std::function<void(double percent, const std::string& step)> progress;
  std::function<void(const std::vector<std::string>& warnings)> warnings;
  std::function<bool()> cancelled;     // polled at every checkpoint (a frame, an RC round)
  std::function<Fault()> abort_fault;  // a cancelled run's fault: the operator's abort, or pmdd stopping
};

// Everything the result holds, computed before anything is written.
struct ProcessedJob {
  ProcessOptions options;
  MeasurementResult maps;
  ResultToStore out;
  MeasurementRecord record;  // the record's final values (Store::finish_measurement)
};

std::variant<ProcessedJob, FaultError> process_job(Job& job, Store& store, const ProcessingHooks& hooks);

// The result directory's files, written into `dir` (finish_measurement's
// temporary, which becomes the result whole): the maps or the
// verification, the kept raw frames as a dataset, a post's stress and
// dies, a study over the earlier members in `store`.
Status write_job_result(const Job& job, const ProcessedJob& p, Store& store, const std::filesystem::path& dir);

}  // namespace pmd::controller
