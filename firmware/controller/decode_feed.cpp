#include "controller/decode_feed.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>

namespace pmd::controller {

DecodeFeed::DecodeFeed(std::vector<FringeFrame> plan, int screen_width_px, int screen_height_px, DecodeOptions options, int nice,
                       Keep keep)
    : plan_(std::move(plan)), screen_w_(screen_width_px), screen_h_(screen_height_px), options_(options),
      keep_(std::move(keep)), thread_([this, nice] { run(nice); }) {}

DecodeFeed::~DecodeFeed() {
  {
    std::lock_guard lock(mu_);
    closed_ = true;
    queue_.clear();
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
}

void DecodeFeed::push(std::size_t k, Image<std::uint16_t>&& image, int bit_depth) {
  {
    std::lock_guard lock(mu_);
    queue_.push_back(Item{k, std::move(image), bit_depth});
    peak_queued_ = std::max(peak_queued_, queue_.size());
  }
  cv_.notify_one();
}

void DecodeFeed::run(int nice) {
  // Raising one's own nice value needs no privilege.
  (void)::setpriority(PRIO_PROCESS, static_cast<id_t>(::gettid()), nice);
  for (;;) {
    Item item;
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return closed_ || !queue_.empty(); });
      if (queue_.empty()) return;  // closed, everything taken
      item = std::move(queue_.front());
      queue_.pop_front();
    }
    if (!status_.ok()) continue;  // the first error stands; the rest is dropped
    if (keep_) {
      keep_status_ = keep_(item.k, item.image, item.bit_depth);
      if (!keep_status_.ok()) {
        status_ = keep_status_;
        continue;
      }
    }
    if (!decoder_) {
      auto d = SequenceDecoder::create(plan_, item.bit_depth, screen_w_, screen_h_, options_);
      if (!d.ok()) {
        status_ = d.error();
        continue;
      }
      decoder_.emplace(std::move(*d));
    }
    status_ = decoder_->add(item.k, std::move(item.image));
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

std::size_t DecodeFeed::peak_frames_held() const { return decoder_ ? decoder_->peak_frames_held() : 0; }

}  // namespace pmd::controller
