// pmd-lab: offline work on datasets and results
// (docs/dataset-format.md "Command line").
#include <cstdio>
#include <exception>

#include "base/version.hpp"
#include "pmd-lab/commands.hpp"

namespace pmd::lab {

int exit_code(const Error& e) {
  switch (e.code) {
    case ErrorCode::kIo:
    case ErrorCode::kNoSpace:
    case ErrorCode::kNumerical:
    case ErrorCode::kTimeout:
    case ErrorCode::kDeviceLost:
    case ErrorCode::kBusy:
    case ErrorCode::kCancelled:
    case ErrorCode::kInternal:
      return 1;
    case ErrorCode::kOutOfTolerance:
      return 3;
    default:
      return 2;
  }
}

}  // namespace pmd::lab

int main(int argc, char** argv) {
  using namespace pmd::lab;
  CLI::App app{"pmd-lab: offline phase-measuring deflectometry (simulate, decode, process, integrate, stress)"};
  app.set_version_flag("--version", pmd::version_line("pmd-lab"));
  app.require_subcommand(1);
  Command run;
  add_simulate(app, &run);
  add_decode(app, &run);
  add_process(app, &run);
  add_integrate(app, &run);
  add_stress(app, &run);
  add_calibrate(app, &run);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // One line, naming the argument; --help gives the full usage.
    std::fprintf(stderr, "pmd-lab: %s\n", e.what());
    return 2;
  }
  try {
    const pmd::Status st = run();
    if (!st.ok()) {
      std::fprintf(stderr, "pmd-lab: %s\n", st.error().message().c_str());
      return exit_code(st.error());
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pmd-lab: internal error: %s\n", e.what());
    return 1;
  }
}
