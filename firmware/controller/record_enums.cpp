#include "controller/record_enums.hpp"

#include <array>
#include <utility>

namespace pmd::controller {
namespace {

template <class E, std::size_t N>
const char* word_of(E v, const std::array<std::pair<E, const char*>, N>& words) {
  for (const auto& [e, w] : words)
    if (e == v) return w;
  return words[0].second;
}

template <class E, std::size_t N>
Expected<E> parse_word(const std::string& text, const std::string& field, const std::array<std::pair<E, const char*>, N>& words) {
  std::string list;
  for (const auto& [e, w] : words) {
    if (text == w) return e;
    list += (list.empty() ? "" : ", ") + std::string(w);
  }
  return invalid(field, "must be one of " + list + ", got \"" + text + "\"");
}

constexpr std::array<std::pair<MeasurementKind, const char*>, 3> kKinds{
    {{MeasurementKind::kSingle, "single"}, {MeasurementKind::kPre, "pre"}, {MeasurementKind::kPost, "post"}}};
constexpr std::array<std::pair<RecordState, const char*>, 5> kStates{{{RecordState::kRunning, "running"},
                                                                       {RecordState::kDone, "done"},
                                                                       {RecordState::kFailed, "failed"},
                                                                       {RecordState::kAborted, "aborted"},
                                                                       {RecordState::kPurged, "purged"}}};
constexpr std::array<std::pair<Judgement, const char*>, 3> kJudgements{
    {{Judgement::kNone, "none"}, {Judgement::kPass, "pass"}, {Judgement::kFail, "fail"}}};

}  // namespace

const char* to_string(MeasurementKind kind) { return word_of(kind, kKinds); }
const char* to_string(RecordState state) { return word_of(state, kStates); }
const char* to_string(Judgement judgement) { return word_of(judgement, kJudgements); }

Expected<MeasurementKind> parse_kind(const std::string& text, const std::string& field) { return parse_word(text, field, kKinds); }
Expected<RecordState> parse_record_state(const std::string& text, const std::string& field) { return parse_word(text, field, kStates); }
Expected<Judgement> parse_judgement(const std::string& text, const std::string& field) { return parse_word(text, field, kJudgements); }

}  // namespace pmd::controller
