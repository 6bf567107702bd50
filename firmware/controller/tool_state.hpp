// The tool's state machine as one table: every change of the controller's
// state is checked against it (Controller::transition_locked), and
// docs/architecture.md "States" lists the same rows (a test compares
// them). A change the table does not have is a defect of the controller:
// it is made, so that the tool keeps serving, but logged as an error and
// counted (Controller::unexpected_transitions), and the tests fail on it.
#pragma once

#include <cstddef>
#include <span>
#include <string>

#include "controller/events.hpp"

namespace pmd::controller {

struct Transition {
  State from, to;
  const char* why;
};

// Every allowed change; staying in a state is always allowed.
std::span<const Transition> transition_table();
bool allowed(State from, State to);
// The table as docs/architecture.md "States" has it.
std::string state_table_markdown();

}  // namespace pmd::controller
