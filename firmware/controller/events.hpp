// The controller's event stream: state changes, progress, step names,
// warnings and results, to any number of subscribers (the gRPC streams,
// the PLC server, logs). Publishing never blocks and never waits for a
// subscriber: each has a bounded queue, and one that falls behind loses
// its oldest events and is told how many with a kLost event.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "controller/faults.hpp"

namespace pmd::controller {

enum class State : std::uint8_t { kIdle, kReady, kLoading, kCapturing, kProcessing, kDone, kError, kAborting };
const char* to_string(State s);

struct Event {
  enum class Type : std::uint8_t { kState, kProgress, kWarning, kResult, kLost };
  Type type = Type::kState;
  std::uint64_t sequence = 0;           // numbered by the bus: gaps never happen within one subscriber except after kLost
  std::chrono::system_clock::time_point time;
  State state = State::kIdle;
  std::int64_t measurement_id = 0;      // 0: not about a measurement
  double progress_percent = 0;
  std::string step;                     // "capture 12/48", "decode", "rc round 2", ...
  std::string text;                     // warning or error text
  Fault fault = Fault::kNone;
  std::uint64_t lost = 0;               // kLost: events this subscriber missed
};

// The events the controller publishes, each made in one place.
Event state_event(State s, std::int64_t measurement_id = 0);
Event progress_event(State s, std::int64_t measurement_id, double percent, std::string step);
Event warning_event(std::int64_t measurement_id, std::string text, Fault fault = Fault::kNone);
// A measurement's end: a result stored (no fault), or its fault. Every end
// is one, so that watchers learn the record is final without polling.
Event result_event(std::int64_t measurement_id, Fault fault = Fault::kNone, std::string text = {});

class EventBus;

class Subscription {
 public:
  // The next event, or nothing after `timeout`.
  std::optional<Event> next(std::chrono::milliseconds timeout);
  std::uint64_t lost() const;

 private:
  friend class EventBus;
  explicit Subscription(std::size_t capacity) : capacity_(capacity) {}
  void push(const Event& e);
  std::size_t capacity_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Event> queue_;
  std::uint64_t lost_ = 0, lost_unreported_ = 0;
};

class EventBus {
 public:
  // A subscriber's queue holds `capacity` events (>= 2).
  std::shared_ptr<Subscription> subscribe(std::size_t capacity = 256);
  void publish(Event e);

 private:
  std::mutex mu_;
  std::uint64_t sequence_ = 0;
  std::vector<std::weak_ptr<Subscription>> subscribers_;
};

}  // namespace pmd::controller
