// Frames handed from the capture to a decoding thread as they arrive. The
// thread folds each group of phase steps into the decode as soon as it is
// complete (SequenceDecoder) and lets its frames go, so a wafer's frames
// are never all in memory at once (docs/decisions.md "Decoding during the
// capture"). The capture thread only moves a frame into a queue: the fold
// of a group (tens of milliseconds) never delays the next pattern. Frames
// a recipe keeps are written by the same thread before they are folded.
//
// A frame whose pixels are 16-bit counts already (Mono10/12/16) is decoded
// in the camera's buffer, not copied (hal::counts_view), as long as the
// feed holds fewer than `camera_buffers - 2` of the camera's buffers: the
// camera keeps two to fill, so holding frames never makes it drop one.
// Beyond that, and for the other formats, the frame is converted to counts
// and its buffer given back at once.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include "hal/frame.hpp"
#include "hal/thread_priority.hpp"
#include "metrology/core/grid.hpp"
#include "metrology/core/image_view.hpp"
#include "base/status.hpp"
#include "metrology/fringe/decode.hpp"
#include "metrology/fringe/pattern.hpp"

namespace pmd::controller {

class DecodeFeed {
 public:
  // Where a frame goes before it is folded, when the recipe keeps its raw
  // frames: called on the decoding thread, frame by frame, so the frames
  // are written as they come instead of all held until the capture ends.
  using Keep = std::function<Status(std::size_t k, ImageView<std::uint16_t> image, int bit_depth)>;

  // The plan's frames, to be decoded for a screen of the given size. The
  // thread runs at `priority` (the processing worker's: bulk work that
  // yields to the sequencer's timing and the API). `camera_buffers`: the
  // camera's pool (its CameraSettings::buffers).
  DecodeFeed(std::vector<FringeFrame> plan, int screen_width_px, int screen_height_px, DecodeOptions options, hal::BulkPriority priority,
             int camera_buffers, Keep keep = {});
  ~DecodeFeed();  // stops the thread; frames not yet decoded are dropped
  DecodeFeed(const DecodeFeed&) = delete;
  DecodeFeed& operator=(const DecodeFeed&) = delete;

  // Frame k of the plan, with the camera's bit depth (the same for every
  // frame of a capture). Never blocks on the decoding. Errors: a frame
  // that must be converted and cannot be (kFormat; kInternal when out of
  // memory).
  Status push(std::size_t k, hal::Frame&& frame, int bit_depth);
  // After the last frame: waits for the thread and finishes the decode.
  // The first error of any step (a bad plan, a frame of another size) is
  // the result. Once only. A failure to keep a frame stops the decode
  // too; kept() says which it was.
  Expected<DecodeResult> finish();
  // After finish(): the first error of `keep` (nothing decoded after it).
  const Status& kept() const { return keep_status_; }

  // The most frames the decoder held at once (not counting the queue);
  // read after finish(), when the thread is joined.
  std::size_t peak_frames_held() const;
  // The most frames that waited in the queue at once (the decoding, or the
  // keeping, fell behind the capture by that many).
  std::size_t peak_queued() const;
  // Frames decoded in the camera's buffer, and frames converted (copied).
  std::size_t frames_in_place() const;
  std::size_t frames_copied() const;
  // The most camera buffers held at once (at most camera_buffers - 2).
  std::size_t peak_in_place() const;

 private:
  struct Item {
    std::size_t k = 0;
    Image<std::uint16_t> image;           // a converted frame
    ImageView<std::uint16_t> view;        // or one in its camera buffer,
    std::shared_ptr<const void> owner;    // which this holds
    int bit_depth = 0;
  };
  void run(hal::BulkPriority priority);

  std::vector<FringeFrame> plan_;
  int screen_w_, screen_h_;
  DecodeOptions options_;
  int max_in_place_;
  Keep keep_;
  // Camera buffers held now (in the queue or the decoder); shared with the
  // owners, which may outlive a moment of the feed's teardown.
  std::shared_ptr<std::atomic<int>> in_place_now_ = std::make_shared<std::atomic<int>>(0);
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Item> queue_;
  std::size_t peak_queued_ = 0, in_place_ = 0, copied_ = 0, peak_in_place_ = 0;
  bool closed_ = false;
  // Written by the thread only, read after it is joined.
  std::optional<SequenceDecoder> decoder_;
  Status status_ = Status::Ok();
  Status keep_status_ = Status::Ok();
  std::thread thread_;
};

}  // namespace pmd::controller
