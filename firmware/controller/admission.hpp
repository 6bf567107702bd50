// Admission: what a request becomes before it takes a queue place. Each
// request is checked whole (its fields, its recipe as stored, a post's
// pre, a study's members, a reference sphere's numbers, a stored
// calibration) and refused with one fault naming the field; nothing is
// recorded for a refused request. What is admitted is a Job, which the
// controller queues and records (Controller::start, verify, reprocess).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "controller/calibrations.hpp"
#include "controller/controller.hpp"
#include "controller/faults.hpp"
#include "controller/job.hpp"
#include "controller/store.hpp"

namespace pmd::controller {

using JobOrFault = std::variant<std::unique_ptr<Job>, FaultError>;

// A wafer's measurement: the recipe named (on a simulated tool, a sim
// wafer's built-in one when none is), a post paired with the wafer's
// latest pre.
JobOrFault start_job(Store& store, const hal::Simulation* simulation, const StartRequest& req);
// A reference sphere's measurement; the geometry is set when the request
// names another calibration than the active one (else calibration_id is
// empty: the controller takes the active one as it queues the job).
JobOrFault verify_job(Store& store, const Calibrations& calibrations, const VerifyRequest& req);
// A done measurement's kept frames processed again, with the geometry
// they were taken with.
JobOrFault reprocess_job(Store& store, const ReprocessRequest& req);

// 411 study_invalid naming "study_of", or nothing (StartRequest::study_of).
std::optional<FaultError> study_refusal(Store& store, const std::vector<std::int64_t>& ids, const std::string& wafer_id, MeasurementKind kind,
                                        const std::string& recipe, int recipe_version);

// The built-in recipes of the simulated wafers, stored like any other so
// that a measurement records a name and version.
Status put_builtin_recipes(Store& store);

// The record an admitted job begins with (Store::begin_measurement, which
// stamps its start).
MeasurementRecord begin_record(const Job& job);

}  // namespace pmd::controller
