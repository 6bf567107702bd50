// scene.json (pmd-lab simulate): scene_from_json() with all its checks,
// then the scene written back must read back.
#include "json/json_fields.hpp"
#include "fuzz_common.hpp"
#include "sim/scene.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace pmd;
  const auto j = jf::parse_json_text(fuzz::as_text(data, size), "scene.json");
  if (!j.ok()) return 0;
  const auto s = sim::scene_from_json(*j);
  fuzz::report(s);
  if (s.ok()) fuzz::must_read_back(sim::scene_from_json(sim::scene_to_json(*s)));
  return 0;
}
