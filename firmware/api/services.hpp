// The pmd.v1 services of pmdd (server.cpp builds them). Each handler first
// checks the caller's token against the method's least role (access.hpp),
// then calls the controller or its store; nothing here blocks the
// sequencer: streams read the event bus through bounded subscriptions.
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <string>

#include <grpcpp/impl/service_type.h>
#include <nlohmann/json.hpp>

#include "api/access.hpp"
#include "api/request_ids.hpp"
#include "api/server.hpp"
#include "controller/controller.hpp"

namespace pmd::api {

struct Shared {
  controller::Controller& controller;
  ApiConfig config;
  Access access;
  AuditLog audit;
  RequestIds request_ids;  // Start and Reprocess made idempotent
  // The config as stored (Config.Set writes it), and the one running:
  // config.document as pmdd started, with the keys Config.Set applied at
  // once (the log's levels, the quota). Both under config_mu.
  std::mutex config_mu;
  nlohmann::json stored_config;
  nlohmann::json live_config;
  std::atomic<bool> stopping{false};

  // The caller's role for `method` ("Put") of `service` ("pmd.v1.Recipes"),
  // or the refusal.
  grpc::Status check(grpc::ServerContext* context, const char* service, const char* method,
                     Caller* caller);
  // An audit line for a change; its failure is logged, not answered (the
  // change itself succeeded or failed already).
  void audit_change(const Caller& caller, const char* method, const std::string& target, const std::string& outcome);
};

std::unique_ptr<grpc::Service> make_tool_service(Shared& shared);
std::unique_ptr<grpc::Service> make_recipes_service(Shared& shared);
std::unique_ptr<grpc::Service> make_measurements_service(Shared& shared);
std::unique_ptr<grpc::Service> make_calibration_service(Shared& shared);
std::unique_ptr<grpc::Service> make_config_service(Shared& shared);

// UNIMPLEMENTED for a method not served yet, after the caller's token
// was checked like any other's.
grpc::Status not_yet(Shared& s, grpc::ServerContext* ctx, const char* service, const char* method);

// The capabilities this daemon serves (SPEC.md "Compatibility").
std::vector<std::string> capabilities();

}  // namespace pmd::api
