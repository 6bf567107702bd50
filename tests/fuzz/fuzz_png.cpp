// The frame reader: PNG header checks, then OpenCV's decoder (libpng, not
// instrumented: coverage guides through our checks, ASan watches our code
// and the copies out of the decoded image).
#include "dataset/images.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace pmd;
  const auto img = decode_frame_png(fuzz::as_bytes(data, size), "frame.png");
  fuzz::report(img);
  if (img.ok() && img->data.size() != static_cast<std::size_t>(img->width) * static_cast<std::size_t>(img->height))
    __builtin_trap();
  return 0;
}
