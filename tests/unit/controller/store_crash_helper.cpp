// Writes measurements into a store until it is killed (test_store's crash
// test sends SIGKILL at a random moment). Every third wafer is measured as a
// pre and then a post paired with it, so purges under the quota meet the
// rule that a referenced pre stays. Progress goes to LOG with write(2),
// unbuffered: what the log says is done, the store must still hold.
//
// usage: store_crash_helper STATE_DIR LOG FILES BYTES_PER_FILE QUOTA_BYTES
#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "controller/store.hpp"
#include "store_pattern.hpp"

namespace {

void log_line(int fd, const std::string& line) {
  const std::string text = line + "\n";
  if (::write(fd, text.data(), text.size()) != static_cast<ssize_t>(text.size())) std::_Exit(3);
}

[[noreturn]] void die(const std::string& what) {
  std::fprintf(stderr, "store_crash_helper: %s\n", what.c_str());
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 6) die("usage: store_crash_helper STATE_DIR LOG FILES BYTES_PER_FILE QUOTA_BYTES");
  const int files = std::atoi(argv[3]);
  const std::size_t size = std::strtoull(argv[4], nullptr, 10);
  const int log_fd = ::open(argv[2], O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (log_fd < 0) die("cannot open the log");

  pmd::controller::StoreOptions options;
  options.quota_bytes = std::strtoull(argv[5], nullptr, 10);
  options.interrupted_error_code = 99;
  auto opened = pmd::controller::Store::open(argv[1], options);
  if (!opened.ok()) die(opened.error().message());
  auto& store = **opened;
  auto version = store.put_recipe("crash", R"({"kind": "any"})");
  if (!version.ok()) die(version.error().message());
  log_line(log_fd, "open");

  for (long n = 0;; ++n) {
    // Wafer ids unique per process life: a pre's pairing is never ambiguous.
    const std::string wafer = "w" + std::to_string(::getpid()) + "-" + std::to_string(n);
    using pmd::controller::MeasurementKind;
    const std::vector<MeasurementKind> kinds = n % 3 == 0 ? std::vector<MeasurementKind>{MeasurementKind::kPre, MeasurementKind::kPost}
                                                          : std::vector<MeasurementKind>{MeasurementKind::kSingle};
    for (const auto& kind : kinds) {
      pmd::controller::MeasurementRecord draft;
      draft.wafer_id = wafer;
      draft.kind = kind;
      draft.recipe_name = "crash";
      draft.recipe_version = *version;
      if (draft.kind == MeasurementKind::kPost) {
        auto pre = store.latest_pre(wafer);
        if (!pre.ok() || !*pre) die("post without its pre");
        draft.pre_id = (*pre)->id;
      }
      auto id = store.begin_measurement(draft);
      if (!id.ok()) die(id.error().message());
      log_line(log_fd, "begin " + std::to_string(*id));
      pmd::controller::MeasurementRecord final_fields;
      final_fields.stress_mean_mpa = static_cast<double>(*id);
      auto done = store.finish_measurement(
          *id, [&](const std::filesystem::path& dir) { return pmd::test::write_pattern(dir, *id, files, size); },
          final_fields);
      if (!done.ok()) die(done.error().message());
      log_line(log_fd, "done " + std::to_string(*id));
    }
  }
}
