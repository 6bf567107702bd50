#include "api/request_ids.hpp"

#include "controller/daemon_log.hpp"
#include "controller/store.hpp"

namespace pmd::api {

Status RequestIds::check(const std::string& request_id) {
  if (request_id.size() > 64) return invalid("request_id", "must be 1 .. 64 printable ASCII characters, got " + std::to_string(request_id.size()));
  for (unsigned char c : request_id)
    if (c < 0x20 || c > 0x7e) return invalid("request_id", "must be printable ASCII");
  return Status::Ok();
}

void RequestIds::remember_in_memory(const std::string& key, Entry e) {
  if (!by_key_.emplace(key, std::move(e)).second) return;
  order_.push_back(key);
  if (order_.size() > kCapacity) {
    by_key_.erase(order_.front());
    order_.pop_front();
  }
}

Expected<RequestIds::Outcome> RequestIds::once(const std::string& method, const std::string& request_id, const std::string& parameters,
                                               const std::function<std::optional<std::int64_t>()>& start) {
  if (request_id.empty()) {
    const std::optional<std::int64_t> id = start();
    return id ? Outcome{*id, false, false} : Outcome{0, false, true};
  }
  PMD_TRY(check(request_id));
  const std::string key = method + '\n' + request_id;
  std::lock_guard lock(mu_);  // a Start is quick (checks and one row): holding it keeps the race out
  auto it = by_key_.find(key);
  if (it == by_key_.end() && store_ != nullptr) {
    // Not seen since this pmdd started: perhaps by the one before it.
    PMD_TRY_ASSIGN(const auto kept, store_->find_request_id(key));
    if (kept) {
      remember_in_memory(key, Entry{kept->parameters, kept->measurement_id});
      it = by_key_.find(key);
    }
  }
  if (it != by_key_.end()) {
    if (it->second.parameters != parameters)
      return invalid("request_id", "\"" + request_id + "\" was used for another " + method + " request");
    return Outcome{it->second.id, true, false};
  }
  const std::optional<std::int64_t> id = start();
  if (!id) return Outcome{0, false, true};
  remember_in_memory(key, Entry{parameters, *id});
  if (store_ != nullptr) {
    if (Status st = store_->remember_request_id(key, {parameters, *id}, kCapacity); !st.ok())
      controller::log_of(controller::LogComponent::kApi)
          ->warn("request id {} of {} started measurement {}, but could not be stored (a retry after a restart would start another): {}",
                 request_id, method, *id, st.error().message());
  }
  return Outcome{*id, false, false};
}

}  // namespace pmd::api
