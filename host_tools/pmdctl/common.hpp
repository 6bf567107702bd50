// pmdctl's shared pieces: the global options, the exit codes, the
// connection, and the printing every command group uses (docs/pmdctl.md).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "pmd/client.hpp"

namespace pmdctl {

using nlohmann::json;

enum Exit : int { kOk = 0, kFailed = 1, kUsage = 2, kNoConnect = 3, kAuth = 4, kUnimplemented = 5, kOutput = 6, kNotPassed = 7 };

struct Globals {
  std::string socket, host, token_file, role, token;
  std::string tls_cert, tls_fingerprint, tls_name = "pmdd";
  bool json = false;
  double timeout_s = 10;
};

int exit_code_for(const pmd::RpcError& e);
// Prints the error for a person (and as JSON on stdout with --json) and
// returns the exit code.
int report(const Globals& g, const pmd::RpcError& e, const std::string& doing = {});
int usage_error(const Globals& g, const std::string& message);
pmd::Result<std::unique_ptr<pmd::Client>> connect(const Globals& g);
json optional_number(bool has, double v);
json to_json(const pmd::v1::Measurement& m);
json to_json(const pmd::v1::ErrorDetail& d);
json grid_json(const pmd::v1::Grid& g);
std::string time_text(std::int64_t unix_ms);
std::string fixed(double v, int digits);
void print_record(const pmd::v1::Measurement& m);
pmd::Result<std::string> read_file(const std::string& path);
int write_output(const Globals& g, const std::string& path, const std::string& bytes);
bool serves(const pmd::Client& c, const char* capability);
int not_served(const Globals& g, const pmd::Client& c, const char* what, const char* capability);

// The command groups: each adds its subcommands to `app`; their callbacks
// read `g` (filled by the global options) and store their exit code in
// `*code`.
void add_status_commands(CLI::App& app, const Globals& g, int* code);       // status, watch
void add_recipe_commands(CLI::App& app, const Globals& g, int* code);       // recipe list|show|put|validate|rm
void add_measure_commands(CLI::App& app, const Globals& g, int* code);      // measure, study repeat, reprocess
void add_results_commands(CLI::App& app, const Globals& g, int* code);      // results list|show, fetch
void add_calibrate_commands(CLI::App& app, const Globals& g, int* code);    // calibrate list|upload|activate|verify
void add_plc_command(CLI::App& app, const Globals& g, int* code);           // plc
void add_config_commands(CLI::App& app, const Globals& g, int* code);       // config get|set

}  // namespace pmdctl
