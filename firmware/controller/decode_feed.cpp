#include "controller/decode_feed.hpp"

#include <algorithm>

namespace pmd::controller {

DecodeFeed::DecodeFeed(std::vector<FringeFrame> plan, int screen_width_px, int screen_height_px, DecodeOptions options, hal::BulkPriority priority,
                       int camera_buffers, Keep keep)
    : plan_(std::move(plan)), screen_w_(screen_width_px), screen_h_(screen_height_px), options_(options),
      max_in_place_(std::max(0, camera_buffers - 2)), keep_(std::move(keep)), thread_([this, priority] { run(priority); }) {}

DecodeFeed::~DecodeFeed() {
  {
    std::lock_guard lock(mu_);
    closed_ = true;
    queue_.clear();
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
}

Status DecodeFeed::push(std::size_t k, hal::Frame&& frame, int bit_depth) {
  Item item;
  item.k = k;
  item.bit_depth = bit_depth;
  const std::optional<ImageView<std::uint16_t>> in_place = hal::counts_view(frame);
  int held = in_place_now_->load();
  if (in_place && held < max_in_place_) {
    // The camera's buffer goes back when the decoder lets the owner go.
    // Only this (the capture) thread adds, so the count cannot pass the
    // bound between the test and the add.
    held = in_place_now_->fetch_add(1) + 1;
    item.view = *in_place;
    item.owner = std::shared_ptr<const hal::Frame>(new hal::Frame(std::move(frame)), [count = in_place_now_](const hal::Frame* f) {
      delete f;
      count->fetch_sub(1);
    });
  } else {
    PMD_TRY(hal::to_counts(frame.info(), frame.bytes(), item.image));
    frame.reset();
  }
  {
    std::lock_guard lock(mu_);
    ++(item.owner ? in_place_ : copied_);
    if (item.owner) peak_in_place_ = std::max(peak_in_place_, static_cast<std::size_t>(held));
    queue_.push_back(std::move(item));
    peak_queued_ = std::max(peak_queued_, queue_.size());
  }
  cv_.notify_one();
  return Status::Ok();
}

void DecodeFeed::run(hal::BulkPriority priority) {
  hal::make_bulk_thread(priority);
  for (;;) {
    Item item;
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return closed_ || !queue_.empty(); });
      if (queue_.empty()) return;  // closed, everything taken
      item = std::move(queue_.front());
      queue_.pop_front();
    }
    if (!keep_status_.ok()) continue;  // a frame that could not be kept ends both
    if (keep_) {
      keep_status_ = keep_(item.k, item.owner ? item.view : view(item.image), item.bit_depth);
      if (!keep_status_.ok()) {
        if (status_.ok()) status_ = keep_status_;
        continue;
      }
    }
    // The first decode error stands and later frames are not decoded; they
    // are still kept: a capture-only view without fringes (a calibration
    // board) decodes nothing and is all its frames.
    if (!status_.ok()) continue;
    if (!decoder_) {
      auto d = SequenceDecoder::create(plan_, item.bit_depth, screen_w_, screen_h_, options_);
      if (!d.ok()) {
        status_ = d.error();
        continue;
      }
      decoder_.emplace(std::move(*d));
    }
    status_ = item.owner ? decoder_->add(item.k, item.view, std::move(item.owner)) : decoder_->add(item.k, std::move(item.image));
  }
}

Expected<DecodeResult> DecodeFeed::finish() {
  {
    std::lock_guard lock(mu_);
    closed_ = true;
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
  if (!status_.ok()) return status_.error();
  if (!decoder_) return invalid("frames", "no frames given");
  return decoder_->finish();
}

std::size_t DecodeFeed::peak_queued() const {
  std::lock_guard lock(mu_);
  return peak_queued_;
}

std::size_t DecodeFeed::frames_in_place() const {
  std::lock_guard lock(mu_);
  return in_place_;
}

std::size_t DecodeFeed::peak_in_place() const {
  std::lock_guard lock(mu_);
  return peak_in_place_;
}

std::size_t DecodeFeed::frames_copied() const {
  std::lock_guard lock(mu_);
  return copied_;
}

std::size_t DecodeFeed::peak_frames_held() const { return decoder_ ? decoder_->peak_frames_held() : 0; }

}  // namespace pmd::controller
