// Idempotent Start and Reprocess (StartRequest.request_id, SPEC.md): the
// measurement each client-made request id started, so that a client whose
// call timed out without an answer can send it again without starting a
// second measurement. Held in memory for the last kCapacity ids: a pmdd
// restart aborts what was running anyway (docs/api.md).
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

#include "base/status.hpp"

namespace pmd::api {

class RequestIds {
 public:
  static constexpr std::size_t kCapacity = 4096;

  // What once() did.
  struct Outcome {
    std::int64_t id = 0;    // the measurement
    bool repeated = false;  // an earlier request with this id made it
    bool failed = false;    // `start` failed (and kept its own error)
  };

  // `request_id` empty: runs `start`. Otherwise the measurement an earlier
  // request of this `method` with this id started, if its parameters (a
  // canonical text of the request) are the same; an error naming
  // request_id if they differ or the id is not 1 .. 64 printable ASCII.
  // Requests with ids are serialized, so a retry that races its original
  // still finds it. `start` returns the new id, or nullopt when it failed
  // (keeping its error); nothing is remembered then: a retry tries again.
  template <class Start>
  Expected<Outcome> once(const std::string& method, const std::string& request_id, const std::string& parameters, Start&& start);

 private:
  struct Entry {
    std::string parameters;
    std::int64_t id = 0;
  };
  Status check(const std::string& request_id) const;
  std::mutex mu_;
  std::unordered_map<std::string, Entry> by_key_;
  std::deque<std::string> order_;  // oldest first, for the bound
};

template <class Start>
Expected<RequestIds::Outcome> RequestIds::once(const std::string& method, const std::string& request_id, const std::string& parameters,
                                               Start&& start) {
  if (request_id.empty()) {
    const std::optional<std::int64_t> id = start();
    return id ? Outcome{*id, false, false} : Outcome{0, false, true};
  }
  PMD_TRY(check(request_id));
  const std::string key = method + '\n' + request_id;
  std::lock_guard lock(mu_);  // a Start is quick (checks and one row): holding it keeps the race out
  if (auto it = by_key_.find(key); it != by_key_.end()) {
    if (it->second.parameters != parameters)
      return invalid("request_id", "\"" + request_id + "\" was used for another " + method + " request");
    return Outcome{it->second.id, true, false};
  }
  const std::optional<std::int64_t> id = start();
  if (!id) return Outcome{0, false, true};
  by_key_.emplace(key, Entry{parameters, *id});
  order_.push_back(key);
  if (order_.size() > kCapacity) {
    by_key_.erase(order_.front());
    order_.pop_front();
  }
  return Outcome{*id, false, false};
}

}  // namespace pmd::api
