#include "controller/events.hpp"

#include <algorithm>

namespace pmd::controller {

const char* to_string(State s) {
  switch (s) {
    case State::kIdle: return "idle";
    case State::kReady: return "ready";
    case State::kLoading: return "loading";
    case State::kCapturing: return "capturing";
    case State::kProcessing: return "processing";
    case State::kDone: return "done";
    case State::kError: return "error";
    case State::kAborting: return "aborting";
  }
  return "idle";
}

void Subscription::push(const Event& e) {
  {
    std::lock_guard lock(mu_);
    if (queue_.size() >= capacity_) {
      queue_.pop_front();  // the oldest goes: the newest state is what a late reader needs
      ++lost_;
      ++lost_unreported_;
    }
    queue_.push_back(e);
  }
  cv_.notify_one();
}

std::optional<Event> Subscription::next(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mu_);
  if (!cv_.wait_for(lock, timeout, [&] { return !queue_.empty() || lost_unreported_ > 0; })) return std::nullopt;
  if (lost_unreported_ > 0) {
    Event e;
    e.type = Event::Type::kLost;
    e.time = std::chrono::system_clock::now();
    e.lost = lost_unreported_;
    lost_unreported_ = 0;
    return e;
  }
  Event e = std::move(queue_.front());
  queue_.pop_front();
  return e;
}

std::uint64_t Subscription::lost() const {
  std::lock_guard lock(mu_);
  return lost_;
}

std::shared_ptr<Subscription> EventBus::subscribe(std::size_t capacity) {
  std::shared_ptr<Subscription> s(new Subscription(std::max<std::size_t>(capacity, 2)));
  std::lock_guard lock(mu_);
  subscribers_.push_back(s);
  return s;
}

void EventBus::publish(Event e) {
  // Numbered and queued under one lock, so that events published at once
  // from two threads (the sequencer's and the worker's) reach every
  // subscriber in the order of their numbers. Each push is a deque
  // operation under that subscriber's lock, which no reader holds long:
  // publishing still never waits for a subscriber.
  std::lock_guard lock(mu_);
  e.sequence = ++sequence_;
  if (e.time.time_since_epoch().count() == 0) e.time = std::chrono::system_clock::now();
  std::erase_if(subscribers_, [&](const std::weak_ptr<Subscription>& w) {
    auto s = w.lock();
    if (!s) return true;  // the subscriber is gone
    s->push(e);
    return false;
  });
}

Event state_event(State s, std::int64_t measurement_id) {
  Event e;
  e.type = Event::Type::kState;
  e.state = s;
  e.measurement_id = measurement_id;
  return e;
}

Event progress_event(State s, std::int64_t measurement_id, double percent, std::string step) {
  Event e;
  e.type = Event::Type::kProgress;
  e.state = s;
  e.measurement_id = measurement_id;
  e.progress_percent = percent;
  e.step = std::move(step);
  return e;
}

Event warning_event(std::int64_t measurement_id, std::string text, Fault fault) {
  Event e;
  e.type = Event::Type::kWarning;
  e.measurement_id = measurement_id;
  e.fault = fault;
  e.text = std::move(text);
  return e;
}

Event result_event(std::int64_t measurement_id, Fault fault, std::string text) {
  Event e;
  e.type = Event::Type::kResult;
  e.measurement_id = measurement_id;
  e.fault = fault;
  e.text = std::move(text);
  if (fault == Fault::kNone) e.progress_percent = 100;
  return e;
}

}  // namespace pmd::controller
