// The map reader: TIFF header checks (classic and BigTIFF), then OpenCV's
// decoder (libtiff, not instrumented).
#include "dataset/images.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace pmd;
  const auto img = decode_tiff(fuzz::as_bytes(data, size), "map.tif");
  fuzz::report(img);
  if (img.ok() && img->data.size() != static_cast<std::size_t>(img->width) * static_cast<std::size_t>(img->height))
    __builtin_trap();
  return 0;
}
