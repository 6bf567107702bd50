// The C++ SDK in one page: connect, show the tool, measure a wafer, follow
// it, print its results and save one map's values as CSV.
//
//   pmd_example_cpp TARGET WAFER_ID [MAP] [OUT.csv]
//   pmd_example_cpp unix:/var/lib/pmdd/pmdd.sock sim-300-200 height height.csv
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>

#include "pmd/client.hpp"

int main(int argc, char** argv) {
  if (argc < 3) {
    std::cerr << "usage: pmd_example_cpp TARGET WAFER_ID [MAP] [OUT.csv]\n";
    return 2;
  }
  pmd::ConnectOptions options;
  options.target = argv[1];
  options.role = "operator";  // from the tokens file beside the socket
  auto client = pmd::Client::connect(options);
  if (!client) {
    std::cerr << "connect: " << client.error().describe() << "\n";
    return 3;
  }
  pmd::Client& c = **client;
  std::cout << "pmdd " << c.cached_info().daemon_version() << ", API " << c.cached_info().api_major() << "."
            << c.cached_info().api_minor() << ", tool " << c.cached_info().tool_id() << "\n";

  auto status = c.status();
  if (!status) {
    std::cerr << "status: " << status.error().describe() << "\n";
    return 1;
  }
  std::cout << "state: " << pmd::to_string(status->state()) << "\n";

  pmd::StartOptions start;
  start.wafer_id = argv[2];
  start.kind = pmd::v1::MEASUREMENT_KIND_PRE;
  auto m = c.start(start);
  if (!m) {
    // A refusal names the fault, the field and what to do.
    std::cerr << "start: " << m.error().describe() << "\n";
    return 1;
  }
  std::cout << "measurement " << m->id() << " started\n";
  auto done = c.watch(m->id(), [](const pmd::v1::MeasurementProgress& p) {
    if (!p.ended()) std::cout << "  " << p.progress_percent() << " % " << p.step() << "\n";
    return true;
  });
  if (!done) {
    std::cerr << "watch: " << done.error().describe() << "\n";
    return 1;
  }
  if (done->state() != pmd::v1::MEASUREMENT_STATE_DONE) {
    std::cerr << "measurement " << done->id() << " " << pmd::to_string(done->state()) << ": " << done->error_message() << "\n";
    return 1;
  }
  std::cout << "done: bow " << done->bow_um() << " um, warp " << done->warp_um() << " um\n";

  auto summary = c.summary(done->id());
  if (!summary) {
    std::cerr << "summary: " << summary.error().describe() << "\n";
    return 1;
  }
  for (const auto& map : summary->maps()) std::cout << "  map " << map.name() << " [" << map.unit() << "]\n";

  const std::string name = argc > 3 ? argv[3] : "height";
  auto map = c.fetch_map(done->id(), name);
  if (!map) {
    std::cerr << "fetch " << name << ": " << map.error().describe() << "\n";
    return 1;
  }
  std::size_t valid = 0;
  for (float v : map->values) valid += std::isfinite(v) ? 1 : 0;
  std::cout << name << ": " << map->grid.nx << " x " << map->grid.ny << " nodes, " << valid << " with data [" << map->unit << "]\n";
  if (argc > 4) {
    std::ofstream out(argv[4]);
    out << "x_mm,y_mm,value\n";
    for (std::uint32_t j = 0; j < map->grid.ny; ++j)
      for (std::uint32_t i = 0; i < map->grid.nx; ++i) {
        const float v = map->values[std::size_t{j} * map->grid.nx + i];
        out << map->grid.x0_mm + i * map->grid.dx_mm << "," << map->grid.y0_mm + j * map->grid.dy_mm << ",";
        if (std::isfinite(v)) out << v;
        out << "\n";
      }
    if (!out) {
      std::cerr << "cannot write " << argv[4] << "\n";
      return 1;
    }
  }
  return 0;
}
