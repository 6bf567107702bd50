// calibration.json: calibration_from_json() with all its checks. An
// accepted file must write back to JSON that reads back.
#include "dataset/calibration_file.hpp"
#include "json/json_fields.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace pmd;
  const auto j = jf::parse_json_text(fuzz::as_text(data, size), "calibration.json");
  if (!j.ok()) return 0;
  const auto c = calibration_from_json(*j, "calibration.json");
  fuzz::report(c);
  if (c.ok()) fuzz::must_read_back(calibration_from_json(calibration_to_json(*c), "calibration.json"));
  return 0;
}
