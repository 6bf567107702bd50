// Frames handed from the capture to a decoding thread as they arrive. The
// thread folds each group of phase steps into the decode as soon as it is
// complete (SequenceDecoder) and lets its frames go, so a wafer's frames
// are never all in memory at once (docs/decisions.md "Decoding during the
// capture"). The capture thread only moves a frame into a queue: the fold
// of a group (tens of milliseconds) never delays the next pattern. Frames
// a recipe keeps are written by the same thread before they are folded.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include "metrology/core/grid.hpp"
#include "metrology/core/status.hpp"
#include "metrology/fringe/decode.hpp"
#include "metrology/fringe/pattern.hpp"

namespace pmd::controller {

class DecodeFeed {
 public:
  // Where a frame goes before it is folded, when the recipe keeps its raw
  // frames: called on the decoding thread, frame by frame, so the frames
  // are written as they come instead of all held until the capture ends.
  using Keep = std::function<Status(std::size_t k, const Image<std::uint16_t>& image, int bit_depth)>;

  // The plan's frames, to be decoded for a screen of the given size. The
  // thread runs at `nice` (the processing worker's: bulk work that yields
  // to the sequencer's timing).
  DecodeFeed(std::vector<FringeFrame> plan, int screen_width_px, int screen_height_px, DecodeOptions options, int nice,
             Keep keep = {});
  ~DecodeFeed();  // stops the thread; frames not yet decoded are dropped
  DecodeFeed(const DecodeFeed&) = delete;
  DecodeFeed& operator=(const DecodeFeed&) = delete;

  // Frame k of the plan, with the camera's bit depth (the same for every
  // frame of a capture). Never blocks on the decoding.
  void push(std::size_t k, Image<std::uint16_t>&& image, int bit_depth);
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

 private:
  struct Item {
    std::size_t k;
    Image<std::uint16_t> image;
    int bit_depth;
  };
  void run(int nice);

  std::vector<FringeFrame> plan_;
  int screen_w_, screen_h_;
  DecodeOptions options_;
  Keep keep_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Item> queue_;
  std::size_t peak_queued_ = 0;
  bool closed_ = false;
  // Written by the thread only, read after it is joined.
  std::optional<SequenceDecoder> decoder_;
  Status status_ = Status::Ok();
  Status keep_status_ = Status::Ok();
  std::thread thread_;
};

}  // namespace pmd::controller
