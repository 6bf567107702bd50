#include "controller/tool_state.hpp"

#include <algorithm>
#include <array>

namespace pmd::controller {
namespace {

using S = State;

constexpr std::array kTransitions{
    Transition{S::kIdle, S::kReady, "the controller started"},
    Transition{S::kReady, S::kLoading, "a start admitted"},
    Transition{S::kDone, S::kLoading, "a start admitted"},
    Transition{S::kProcessing, S::kLoading, "a start admitted while the previous wafer is processed (overlap)"},
    Transition{S::kReady, S::kProcessing, "a reprocessing admitted"},
    Transition{S::kDone, S::kProcessing, "a reprocessing admitted"},
    Transition{S::kLoading, S::kCapturing, "the sample placed and the camera set"},
    Transition{S::kCapturing, S::kProcessing, "the frames handed to the worker"},
    Transition{S::kProcessing, S::kDone, "a result stored and nothing else waits"},
    Transition{S::kLoading, S::kReady, "aborted"},
    Transition{S::kCapturing, S::kReady, "aborted"},
    Transition{S::kProcessing, S::kReady, "aborted, or a reprocessing failed (its fault is its measurement's alone)"},
    Transition{S::kLoading, S::kError, "a fault (of this capture, or of the previous wafer's processing)"},
    Transition{S::kCapturing, S::kError, "a fault (of this capture, or of the previous wafer's processing)"},
    Transition{S::kProcessing, S::kError, "a fault"},
    Transition{S::kError, S::kLoading, "a wafer admitted before the previous one failed goes on to its capture"},
    Transition{S::kError, S::kCapturing, "a wafer admitted before the previous one failed goes on to its capture"},
    Transition{S::kError, S::kProcessing, "a wafer captured while the previous one failed goes on to its processing"},
    Transition{S::kError, S::kReady, "reset"},
};

}  // namespace

std::span<const Transition> transition_table() { return kTransitions; }

bool allowed(State from, State to) {
  return from == to || std::any_of(kTransitions.begin(), kTransitions.end(), [&](const Transition& t) { return t.from == from && t.to == to; });
}

std::string state_table_markdown() {
  std::string md = "| from | to | when |\n|---|---|---|\n";
  for (const Transition& t : kTransitions) md += std::string("| ") + to_string(t.from) + " | " + to_string(t.to) + " | " + t.why + " |\n";
  return md;
}

}  // namespace pmd::controller
