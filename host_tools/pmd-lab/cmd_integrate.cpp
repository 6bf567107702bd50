// pmd-lab integrate --sx SX.tif --sy SY.tif --dx DX --dy DY --out Z.tif
//                   [--method slih|sli|hfli|tfli]
// Slopes (float32 TIFF, NaN = no data) to heights in the unit of DX/DY.
// The integration constant: height 0 at the valid sample nearest the grid
// centre (or --seed-col/--seed-row). Islands not connected to that sample
// are left NaN and reported, or with --islands reject the run fails
// (docs/integration.md).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "dataset/images.hpp"
#include "metrology/integration/integrate.hpp"
#include "pmd-lab/commands.hpp"

namespace pmd::lab {

namespace fs = std::filesystem;

namespace {

struct IntegrateArgs {
  std::string sx, sy, out, method = "slih", islands = "seed";
  double dx = 0, dy = 0;
  int seed_col = -1, seed_row = -1;
};

Status run(const IntegrateArgs& a) {
  if (!(a.dx > 0)) return invalid("--dx", "spacing must be > 0");
  if (!(a.dy > 0)) return invalid("--dy", "spacing must be > 0");
  PMD_TRY_ASSIGN(Integrator method, parse_integrator(a.method));
  auto islands = parse_island_policy(a.islands);
  if (!islands.ok()) return invalid("--islands", islands.error().reason);
  PMD_TRY_ASSIGN(Image<float> sx, read_tiff(a.sx));
  PMD_TRY_ASSIGN(Image<float> sy, read_tiff(a.sy));
  if (sx.width != sy.width || sx.height != sy.height)
    return invalid(a.sy, "is " + std::to_string(sy.width) + "x" + std::to_string(sy.height) + ", " + a.sx + " is " +
                             std::to_string(sx.width) + "x" + std::to_string(sx.height));
  const Grid g{0.0, 0.0, a.dx, a.dy, sx.width, sx.height};
  Map mx(g), my(g);
  for (std::size_t i = 0; i < sx.size(); ++i) {
    mx.v[i] = sx.data[i];
    my.v[i] = sy.data[i];
  }
  // Seed: given, else the valid sample nearest the centre.
  int si = a.seed_col, sj = a.seed_row;
  if (si < 0 || sj < 0) {
    double best = INFINITY;
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        if (!mx.valid(i, j) || !my.valid(i, j)) continue;
        const double d = std::hypot(i - 0.5 * (g.nx - 1), j - 0.5 * (g.ny - 1));
        if (d < best) {
          best = d;
          si = i;
          sj = j;
        }
      }
    if (si < 0) return invalid(a.sx, "no sample where both slopes are finite");
  } else if (si >= g.nx || sj >= g.ny) {
    return invalid("--seed-col", "outside the map");
  }
  IntegrationOptions o;
  o.method = method;
  o.seed_x_mm = g.x(si);
  o.seed_y_mm = g.y(sj);
  o.seed_snap_nodes = 0;
  o.seed_fallback = false;  // the sample named (or chosen valid above) or an error, never another one
  o.islands = *islands;
  IntegrationReport rep;
  auto z = integrate(mx, my, o, nullptr, &rep);
  if (!z.ok()) {
    Error e = z.error();
    if (e.field == "slope_x") e.field = a.sx;
    if (e.field == "slope_y") e.field = a.sy;
    if (e.field == "seed") e.field = "--seed-col/--seed-row";
    if (e.field == "mask") e.field = a.sx + " (mask)";
    return e;
  }
  if (rep.samples_dropped > 0)
    std::fprintf(stderr, "pmd-lab: warning: %zu samples in %d island(s) not connected to the seed left NaN\n",
                 rep.samples_dropped, rep.islands - 1);
  PMD_TRY(write_map_with_sidecar(a.out, *z, "same unit as --dx/--dy"));
  std::printf("integrated %zu samples (%s), seed at column %d row %d; heights in %s\n", rep.samples_used,
              to_string(method), si, sj, a.out.c_str());
  return Status::Ok();
}

}  // namespace

void add_integrate(CLI::App& app, Command* run_out) {
  auto args = std::make_shared<IntegrateArgs>();
  CLI::App* sub = app.add_subcommand("integrate", "integrate slope maps (float32 TIFF) into a height map");
  sub->add_option("--sx", args->sx, "dz/dx, float32 TIFF")->required();
  sub->add_option("--sy", args->sy, "dz/dy, float32 TIFF")->required();
  sub->add_option("--dx", args->dx, "column spacing")->required();
  sub->add_option("--dy", args->dy, "row spacing")->required();
  sub->add_option("--out", args->out, "height map to write (float32 TIFF + .json sidecar)")->required();
  sub->add_option("--method", args->method, "slih | sli | hfli | tfli");
  sub->add_option("--islands", args->islands,
                  "seed: integrate the seed's island, leave the others NaN (warned); reject: fail on several");
  sub->add_option("--seed-col", args->seed_col, "column of the zero-height sample");
  sub->add_option("--seed-row", args->seed_row, "row of the zero-height sample");
  sub->callback([args, run_out] { *run_out = [args] { return run(*args); }; });
}

}  // namespace pmd::lab
