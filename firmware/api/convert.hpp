// Between the controller's types and pmd.v1's messages, and the error
// model of SPEC.md "Errors": a controller fault travels with its number,
// name, field and action; an API-level error (code 0) names its field.
#pragma once

#include <optional>
#include <string>

#include <grpcpp/support/status.h>

#include "controller/controller.hpp"
#include "pmd/v1/measurements.pb.h"
#include "pmd/v1/tool.pb.h"

namespace pmd::api {

v1::ToolState to_proto(controller::State s);
v1::MeasurementKind to_proto(controller::MeasurementKind k);
v1::MeasurementState to_proto(controller::RecordState s);
// The store's word for a state or kind; nothing for UNSPECIFIED. An enum
// number this daemon does not know is an error naming `field`.
Expected<std::optional<controller::RecordState>> from_proto(v1::MeasurementState s, const std::string& field);
Expected<std::optional<controller::MeasurementKind>> from_proto(v1::MeasurementKind k, const std::string& field);

void to_proto(const controller::MeasurementRecord& r, v1::Measurement* m);
void to_proto(const controller::Event& e, v1::Event* out);

// The fault's detail (number, name, action, field, reason).
v1::ErrorDetail detail(const controller::FaultError& f);
v1::ErrorDetail detail(controller::Fault fault, const std::string& reason, const std::string& field = {});
grpc::Status status(const controller::FaultError& f);
// An API-level error: code 0, the field and why.
grpc::Status api_error(grpc::StatusCode code, const std::string& field, const std::string& reason);
// A plain Error (no fault) by its ErrorCode: kNotFound NOT_FOUND,
// kInvalidArgument INVALID_ARGUMENT, kNoSpace RESOURCE_EXHAUSTED, ...
grpc::Status status(const Error& e);

std::int64_t now_unix_ms();

}  // namespace pmd::api
