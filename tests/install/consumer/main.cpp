// Links the installed pmd libraries and calls into two of them: a process
// option check (pipeline) and a file read (dataset), each with its error.
#include <cstdio>

#include "json/json_fields.hpp"
#include "pipeline/measure.hpp"

int main() {
  pmd::ProcessOptions options;
  if (!pmd::validate(options).ok()) {
    std::fprintf(stderr, "default process options refused\n");
    return 1;
  }
  options.grid_mm = -1;
  const pmd::Status bad = pmd::validate(options);
  if (bad.ok() || bad.error().field != "grid_mm") {
    std::fprintf(stderr, "a negative grid spacing was not refused by field\n");
    return 1;
  }
  const auto missing = pmd::read_text("/nonexistent/pmd-consumer");
  if (missing.ok() || missing.error().code != pmd::ErrorCode::kNotFound) {
    std::fprintf(stderr, "reading a missing file did not say so\n");
    return 1;
  }
  std::puts("installed pmd: ok");
  return 0;
}
