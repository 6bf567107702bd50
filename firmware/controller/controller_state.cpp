// The tool's state as the controller keeps it: every change through the
// state table (tool_state.cpp), the status snapshot (with the active
// calibration's validity, which ages while pmdd runs), and the events that
// announce them.
#include <chrono>
#include <thread>

#include "controller/daemon_log.hpp"

#include "controller/controller.hpp"
#include "controller/tool_state.hpp"

namespace pmd::controller {

void Controller::wedge_for_test() {
  log_of(LogComponent::kController)->warn("test hook: the controller's lock is taken and never released (PMDD_TEST_HOOKS=wedge)");
  std::thread([this] {
    mu_.lock();
    for (;;) std::this_thread::sleep_for(std::chrono::hours(1));
  }).detach();
}

void Controller::set_state(State s, std::int64_t id) {
  {
    std::lock_guard lock(mu_);
    transition_locked(s);
    if (s == State::kLoading) status_.current_id = id;
  }
  publish_state(s, id);
}

void Controller::transition_locked(State to) {
  if (!allowed(status_.state, to)) {
    ++unexpected_transitions_;
    log_of(LogComponent::kController)->error("state {} -> {} is not in the state table (controller/tool_state.cpp)", to_string(status_.state), to_string(to));
  }
  status_.state = to;
}

std::uint64_t Controller::unexpected_transitions() const {
  std::lock_guard lock(mu_);
  return unexpected_transitions_;
}

void Controller::publish_state(State s, std::int64_t id) { bus_.publish(state_event(s, id)); }

void Controller::publish_warnings(std::int64_t id, const std::vector<std::string>& warnings) {
  for (const std::string& w : warnings) bus_.publish(warning_event(id, w));
}

void Controller::publish_progress(std::int64_t id, double percent, const std::string& step) {
  State s;
  {
    std::lock_guard lock(mu_);
    status_.progress_percent = percent;
    status_.step = step;
    s = status_.state;
  }
  bus_.publish(progress_event(s, id, percent, step));
}

ToolStatus Controller::status() const {
  ToolStatus s;
  {
    std::lock_guard lock(mu_);
    s = status_;
  }
  // A calibration ages while pmdd runs: the first status that finds it
  // stale says so once, as a warning event and in the log; every start is
  // refused from then on (start()).
  if (auto e = calibrations_->stale()) {
    s.calibration_valid = false;
    s.calibration_problem = e->message();
    if (!stale_reported_.exchange(true)) {
      log_of(LogComponent::kController)->warn("{}", s.calibration_problem);
      bus_.publish(warning_event(0, s.calibration_problem, Fault::kCalibrationInvalid));
    }
  }
  return s;
}

}  // namespace pmd::controller
