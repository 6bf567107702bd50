// Idempotent Start and Reprocess (StartRequest.request_id, SPEC.md): the
// measurement each client-made request id started, so that a client whose
// call timed out without an answer can send it again without starting a
// second measurement, also after pmdd restarted in between: the ids are
// kept in the store's index (controller::Store::remember_request_id, the
// newest kCapacity), with the last ones in memory as well.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

#include "base/status.hpp"

namespace pmd::controller {
class Store;
}

namespace pmd::api {

class RequestIds {
 public:
  static constexpr std::size_t kCapacity = 4096;

  // `store` keeps the ids across restarts; without one (tests of the
  // services alone) they live in memory only.
  explicit RequestIds(controller::Store* store = nullptr) : store_(store) {}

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
  // A store that cannot be read is an error (kIo, the index named); one
  // that cannot be written is logged: the measurement started, and an
  // error would only make the client start it again.
  Expected<Outcome> once(const std::string& method, const std::string& request_id, const std::string& parameters,
                         const std::function<std::optional<std::int64_t>()>& start);

 private:
  struct Entry {
    std::string parameters;
    std::int64_t id = 0;
  };
  static Status check(const std::string& request_id);
  void remember_in_memory(const std::string& key, Entry e);
  controller::Store* store_;
  std::mutex mu_;
  std::unordered_map<std::string, Entry> by_key_;
  std::deque<std::string> order_;  // oldest first, for the bound
};

}  // namespace pmd::api
