#include "controller/job.hpp"

#include "controller/processing.hpp"
#include "dataset/images.hpp"

namespace pmd::controller {

std::optional<FaultError> start_decode(Job& job, const std::vector<FringeFrame>& frames, const std::optional<std::filesystem::path>& spool_dir,
                                       const hal::BulkPriority& priority, int camera_buffers) {
  DecodeFeed::Keep keep;
  if (spool_dir) {
    job.spool.dir = *spool_dir;
    std::error_code ec;
    std::filesystem::remove_all(job.spool.dir, ec);
    std::filesystem::create_directories(job.spool.dir, ec);
    if (ec) return fault(Fault::kStoreWriteFailed, Error{ErrorCode::kIo, job.spool.dir.string(), ec.message()});
    keep = [dir = job.spool.dir](std::size_t k, ImageView<std::uint16_t> image, int bit_depth) {
      return write_frame_png(dir / kept_frame_name(k), image, bit_depth);
    };
  }
  job.decode = std::make_unique<DecodeFeed>(frames, job.screen.width_px, job.screen.height_px, process_options(job.recipe).decode, priority,
                                            camera_buffers, std::move(keep));
  return std::nullopt;
}

}  // namespace pmd::controller
