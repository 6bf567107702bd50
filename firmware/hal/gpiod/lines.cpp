#include <gpiod.h>
#include <time.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include <nlohmann/json.hpp>

#include "hal/config.hpp"
#include "hal/gpiod/backend.hpp"
#include "hal/stage_config.hpp"
#include "json/json_fields.hpp"

namespace pmd::hal::gpiod {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

constexpr const char* kConsumer = "pmdd";

struct ChipDeleter {
  void operator()(gpiod_chip* c) const {
    if (c != nullptr) gpiod_chip_close(c);
  }
};
using ChipPtr = std::unique_ptr<gpiod_chip, ChipDeleter>;

Expected<ChipPtr> open_chip(const std::string& chip, const std::string& field) {
  ChipPtr c(gpiod_chip_open_lookup(chip.c_str()));
  if (!c) {
    const int err = errno;
    return Error{err == ENOENT ? ErrorCode::kNotFound : (err == EACCES || err == EPERM ? ErrorCode::kIo : ErrorCode::kIo), field,
                 "cannot open GPIO chip \"" + chip + "\": " + errno_text(err)};
  }
  return c;
}

// One requested line; released (back to the kernel, which stops driving
// it) when destroyed.
class Line {
 public:
  Line() = default;
  Line(const Line&) = delete;
  Line& operator=(const Line&) = delete;
  Line(Line&& o) noexcept : line_(o.line_), name_(std::move(o.name_)) { o.line_ = nullptr; }
  ~Line() {
    if (line_ != nullptr) gpiod_line_release(line_);
  }

  static Expected<Line> find(gpiod_chip* chip, const IoLine& spec, const std::string& chip_name) {
    Line l;
    l.name_ = "gpio " + chip_name + " line " + spec.line_text() + " (" + spec.name + ")";
    gpiod_line* line = spec.line_offset >= 0 ? gpiod_chip_get_line(chip, static_cast<unsigned>(spec.line_offset))
                                             : gpiod_chip_find_line(chip, spec.line_name.c_str());
    if (line == nullptr)
      return Error{ErrorCode::kNotFound, spec.field, "no line " + spec.line_text() + " on GPIO chip " + chip_name};
    l.line_ = line;
    return l;
  }

  Status request_output(bool active_low, int initial) {
    const int flags = active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
    if (gpiod_line_request_output_flags(line_, kConsumer, flags, initial) != 0) return busy_or_io("cannot drive", errno);
    return Status::Ok();
  }
  Status request_input_events(bool active_low) {
    const int flags = active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
    if (gpiod_line_request_both_edges_events_flags(line_, kConsumer, flags) != 0) return busy_or_io("cannot watch", errno);
    return Status::Ok();
  }

  Status set(bool v) {
    if (gpiod_line_set_value(line_, v ? 1 : 0) != 0) return Error{ErrorCode::kIo, name_, "cannot set: " + errno_text(errno)};
    return Status::Ok();
  }
  Expected<bool> get() const {
    const int v = gpiod_line_get_value(line_);
    if (v < 0) return Error{ErrorCode::kIo, name_, "cannot read: " + errno_text(errno)};
    return v == 1;
  }
  // True when an edge arrived within `wait` (events read and dropped: the
  // level is read afterwards, so only "something changed" matters).
  Expected<bool> edge_within(std::chrono::nanoseconds wait) {
    if (wait.count() < 0) wait = std::chrono::nanoseconds(0);
    timespec ts{static_cast<time_t>(wait.count() / 1000000000), static_cast<long>(wait.count() % 1000000000)};
    const int r = gpiod_line_event_wait(line_, &ts);
    if (r < 0) return Error{ErrorCode::kIo, name_, "cannot wait for an edge: " + errno_text(errno)};
    if (r == 0) return false;
    gpiod_line_event ev{};
    // Drain what is queued, without blocking.
    do {
      if (gpiod_line_event_read(line_, &ev) != 0) return Error{ErrorCode::kIo, name_, "cannot read an edge: " + errno_text(errno)};
      ts = {0, 0};
    } while (gpiod_line_event_wait(line_, &ts) == 1);
    return true;
  }
  const std::string& name() const { return name_; }

 private:
  Error busy_or_io(const char* what, int err) const {
    return Error{err == EBUSY ? ErrorCode::kBusy : ErrorCode::kIo, name_,
                 std::string(what) + ": " + (err == EBUSY ? "the line is in use by another consumer" : errno_text(err))};
  }
  gpiod_line* line_ = nullptr;
  std::string name_;
};

// -------------------------------------------------------------- trigger

class GpioTrigger final : public Trigger {
 public:
  GpioTrigger(ChipPtr chip, IoLine spec, std::string chip_name, PulseSettings pulse)
      : chip_(std::move(chip)), spec_(std::move(spec)), chip_name_(std::move(chip_name)), pulse_(pulse) {}
  ~GpioTrigger() override { (void)disarm(); }

  Status arm() override {
    if (line_) return Status::Ok();
    PMD_TRY_ASSIGN(Line l, Line::find(chip_.get(), spec_, chip_name_));
    // Logical 0 is idle; with active_low the kernel drives the line high.
    PMD_TRY(l.request_output(pulse_.active_low, 0));
    line_.emplace(std::move(l));
    return Status::Ok();
  }
  Status fire() override {
    if (!line_) return Error{ErrorCode::kInvalidArgument, "trigger gpio " + chip_name_ + " line " + spec_.line_text(), "fire before arm"};
    PMD_TRY(line_->set(true));
    // clock_nanosleep on the monotonic clock: a pulse at least `width` long.
    const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(pulse_.width).count();
    timespec ts{static_cast<time_t>(ns / 1000000000), static_cast<long>(ns % 1000000000)};
    while (clock_nanosleep(CLOCK_MONOTONIC, 0, &ts, &ts) == EINTR) {
    }
    const Status s = line_->set(false);
    ++count_;  // the rising edge went out: the camera has started an exposure
    return s;
  }
  std::uint64_t count() const override { return count_; }
  // Idle, then released: the kernel stops driving the line, and the wiring's
  // pull holds it (which is also what happens if the process dies).
  Status disarm() override {
    if (!line_) return Status::Ok();
    const Status s = line_->set(false);
    line_.reset();
    return s;
  }

 private:
  ChipPtr chip_;
  IoLine spec_;
  std::string chip_name_;
  PulseSettings pulse_;
  std::optional<Line> line_;
  std::atomic<std::uint64_t> count_{0};
};

// ---------------------------------------------------------------- stage

class GpioStage final : public StageIo {
 public:
  struct Output {
    IoLine spec;
    Line line;
  };
  struct Input {
    IoLine spec;
    Line line;
  };

  GpioStage(ChipPtr chip, std::vector<Output> outs, std::vector<Input> ins)
      : chip_(std::move(chip)), outs_(std::move(outs)), ins_(std::move(ins)) {}
  ~GpioStage() override { (void)safe_state(); }

  std::vector<std::string> output_names() const override {
    std::vector<std::string> n;
    for (const auto& o : outs_) n.push_back(o.spec.name);
    return n;
  }
  std::vector<std::string> input_names() const override {
    std::vector<std::string> n;
    for (const auto& i : ins_) n.push_back(i.spec.name);
    return n;
  }

  Status set_output(std::string_view name, bool active) override {
    std::lock_guard lock(mu_);
    Output* o = find(outs_, name);
    if (o == nullptr) return unknown("output", name);
    const Status s = o->line.set(active);
    if (!s.ok()) (void)safe_locked();
    return s;
  }
  Expected<bool> output(std::string_view name) override {
    std::lock_guard lock(mu_);
    Output* o = find(outs_, name);
    if (o == nullptr) return unknown("output", name);
    return o->line.get();
  }
  Expected<bool> input(std::string_view name) override {
    std::lock_guard lock(mu_);
    Input* i = find(ins_, name);
    if (i == nullptr) return unknown("input", name);
    // Settled when no edge comes for the debounce time; a line that keeps
    // bouncing for ten debounce times is an error, not a hang.
    const auto deadline = Clock::now() + i->spec.debounce * 10 + milliseconds(1);
    for (;;) {
      PMD_TRY_ASSIGN(const bool v, i->line.get());
      if (i->spec.debounce.count() == 0) return v;
      PMD_TRY_ASSIGN(const bool edge, i->line.edge_within(i->spec.debounce));
      if (!edge) return v;
      if (Clock::now() >= deadline)
        return Error{ErrorCode::kTimeout, i->line.name(), "did not hold a level for " + std::to_string(i->spec.debounce.count()) + " ms (bouncing)"};
    }
  }
  Status wait_input(std::string_view name, bool level, milliseconds timeout) override {
    std::lock_guard lock(mu_);
    Input* i = find(ins_, name);
    if (i == nullptr) return unknown("input", name);
    const auto deadline = Clock::now() + timeout;
    for (;;) {
      PMD_TRY_ASSIGN(const bool v, i->line.get());
      const auto left = deadline - Clock::now();
      if (v == level) {
        if (i->spec.debounce.count() == 0) return Status::Ok();
        PMD_TRY_ASSIGN(const bool edge, i->line.edge_within(std::min<std::chrono::nanoseconds>(i->spec.debounce, std::max(left, Clock::duration::zero()))));
        if (!edge && left >= i->spec.debounce) return Status::Ok();
      } else {
        PMD_TRY_ASSIGN(const bool edge, i->line.edge_within(left));
        (void)edge;
      }
      if (Clock::now() >= deadline)
        return Error{ErrorCode::kTimeout, i->line.name(),
                     std::string("did not become ") + (level ? "active" : "inactive") + " within " + std::to_string(timeout.count()) + " ms"};
    }
  }
  Status safe_state() override {
    std::lock_guard lock(mu_);
    return safe_locked();
  }

 private:
  template <class V>
  static typename V::value_type* find(V& v, std::string_view name) {
    for (auto& x : v)
      if (x.spec.name == name) return &x;
    return nullptr;
  }
  Error unknown(const char* kind, std::string_view name) const {
    return Error{ErrorCode::kNotFound, "stage gpiod", std::string("no ") + kind + " named \"" + std::string(name) + "\" in the config"};
  }
  Status safe_locked() {
    Status first;
    for (auto& o : outs_) {
      const Status s = o.line.set(o.spec.safe);
      if (first.ok() && !s.ok()) first = s;
    }
    return first;
  }

  ChipPtr chip_;
  std::mutex mu_;
  std::vector<Output> outs_;
  std::vector<Input> ins_;
};

}  // namespace

void add_backends(Backends& b) {
  b.triggers["gpiod"] = [](const nlohmann::json& section, const std::string& path, OpenContext&) -> Expected<std::unique_ptr<Trigger>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend", "chip", "line", "width_us", "active_low"}));
    PMD_TRY_ASSIGN(const std::string chip_name, jf::string(section, "chip", path));
    PMD_TRY_ASSIGN(const PulseSettings pulse, parse_pulse_settings(section, path));
    // The line field is read as the stage's lines are: a name or an offset.
    nlohmann::json as_map = {{"outputs", {{"trigger", {{"line", section.contains("line") ? section["line"] : nlohmann::json()}}}}}};
    auto map = parse_io_map(as_map, path, false);
    if (!map.ok()) {
      Error e = map.error();
      e.field = jf::join(path, "line");
      return e;
    }
    IoLine spec = map->outputs.front();
    spec.field = jf::join(path, "line");
    PMD_TRY_ASSIGN(ChipPtr chip, open_chip(chip_name, jf::join(path, "chip")));
    { PMD_TRY_ASSIGN(Line exists, Line::find(chip.get(), spec, chip_name)); }  // a missing line is refused at open, not at arm
    return std::unique_ptr<Trigger>(std::make_unique<GpioTrigger>(std::move(chip), std::move(spec), chip_name, pulse));
  };
  b.stages["gpiod"] = [](const nlohmann::json& section, const std::string& path, OpenContext&) -> Expected<std::unique_ptr<StageIo>> {
    PMD_TRY(jf::check_known_fields(section, path, {"backend", "chip", "outputs", "inputs"}));
    PMD_TRY_ASSIGN(const std::string chip_name, jf::string(section, "chip", path));
    PMD_TRY_ASSIGN(const IoMap map, parse_io_map(section, path, false));
    PMD_TRY_ASSIGN(ChipPtr chip, open_chip(chip_name, jf::join(path, "chip")));
    std::vector<GpioStage::Output> outs;
    std::vector<GpioStage::Input> ins;
    for (const IoLine& spec : map.outputs) {
      PMD_TRY_ASSIGN(Line l, Line::find(chip.get(), spec, chip_name));
      // Requested at the safe level: the line is never driven active by opening.
      PMD_TRY(l.request_output(spec.active_low, spec.safe ? 1 : 0));
      outs.push_back({spec, std::move(l)});
    }
    for (const IoLine& spec : map.inputs) {
      PMD_TRY_ASSIGN(Line l, Line::find(chip.get(), spec, chip_name));
      PMD_TRY(l.request_input_events(spec.active_low));
      ins.push_back({spec, std::move(l)});
    }
    return std::unique_ptr<StageIo>(std::make_unique<GpioStage>(std::move(chip), std::move(outs), std::move(ins)));
  };
}

}  // namespace pmd::hal::gpiod
