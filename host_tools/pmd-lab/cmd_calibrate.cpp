// pmd-lab calibrate camera | screen (issue 4). Placeholder until the
// calibration module lands: the subcommand exists and says so.
#include "pmd-lab/commands.hpp"

namespace pmd::lab {

void add_calibrate(CLI::App& app, Command* run_out) {
  CLI::App* sub = app.add_subcommand("calibrate", "system calibration (camera intrinsics, screen pose)");
  sub->allow_extras();
  sub->callback([run_out] {
    *run_out = [] { return Status(Error{ErrorCode::kInvalidArgument, "calibrate", "not available in this build yet"}); };
  });
}

}  // namespace pmd::lab
