// dataset.json: the parser and every check of read_dataset(), in both
// kinds. An accepted dataset must write back to JSON that reads back.
#include "dataset/dataset.hpp"
#include "json/json_fields.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace pmd;
  const auto j = jf::parse_json_text(fuzz::as_text(data, size), "dataset.json");
  if (!j.ok()) return 0;
  for (DatasetKind kind : {DatasetKind::kMeasurement, DatasetKind::kCalibration}) {
    const auto ds = dataset_from_json(*j, kind);
    fuzz::report(ds);
    if (!ds.ok()) continue;
    fuzz::must_read_back(dataset_from_json(dataset_to_json(*ds), kind));
  }
  return 0;
}
