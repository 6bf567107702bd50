// What a measurement record says in words, as values: its kind, its state
// in the index and its judgement. The words ("pre", "done", "pass") exist
// only at the boundaries: the SQLite index, summary.json, recipes and the
// wire (api/convert.cpp).
#pragma once

#include <ostream>
#include <string>

#include "base/status.hpp"

namespace pmd::controller {

enum class MeasurementKind { kSingle, kPre, kPost };
enum class RecordState { kRunning, kDone, kFailed, kAborted, kPurged };
enum class Judgement { kNone, kPass, kFail };

const char* to_string(MeasurementKind kind);
const char* to_string(RecordState state);
const char* to_string(Judgement judgement);

// Errors name `field` and list the words it may be.
Expected<MeasurementKind> parse_kind(const std::string& text, const std::string& field);
Expected<RecordState> parse_record_state(const std::string& text, const std::string& field);
Expected<Judgement> parse_judgement(const std::string& text, const std::string& field);

// For logs and test messages.
inline std::ostream& operator<<(std::ostream& os, MeasurementKind v) { return os << to_string(v); }
inline std::ostream& operator<<(std::ostream& os, RecordState v) { return os << to_string(v); }
inline std::ostream& operator<<(std::ostream& os, Judgement v) { return os << to_string(v); }

}  // namespace pmd::controller
