// pmd-lab subcommands. Each registers its options on the CLI11 app and
// returns a callback that runs it; main() maps errors to exit codes.
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

#include "base/status.hpp"

namespace pmd::lab {

using Command = std::function<Status()>;

// Each adds a subcommand to `app` and stores its runner in `*run`.
void add_decode(CLI::App& app, Command* run);
void add_simulate(CLI::App& app, Command* run);
void add_process(CLI::App& app, Command* run);
void add_integrate(CLI::App& app, Command* run);
void add_stress(CLI::App& app, Command* run);
void add_calibrate(CLI::App& app, Command* run);  // calibrate camera | screen | verify
void add_calibrate_verify(CLI::App* calibrate, Command* run);

// Exit status for an error: 2 for bad input (the user can fix it), 1 for a
// failure of the machine (disk, solver), 3 for a valid measurement out of
// its tolerance (calibrate verify).
int exit_code(const Error& e);

}  // namespace pmd::lab
