// Durable writes as a daemon relies on them: whole files and directories,
// concurrent writers that never share a temporary, a result directory that
// is never missing while it is replaced, no descriptor leaked on failure.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "dataset/files.hpp"

namespace pmd {
namespace {

namespace fs = std::filesystem;

class Files : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("pmd_files_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::permissions(dir_, fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(dir_, ec);
  }
  // Every name in dir_ (temporaries would show up here under any name).
  std::set<std::string> names() const {
    std::set<std::string> s;
    for (const auto& e : fs::directory_iterator(dir_)) s.insert(e.path().filename().string());
    return s;
  }
  fs::path dir_;
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

int open_descriptors() {
  int n = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator("/proc/self/fd")) ++n;
  return n;
}

// Runs fn in a child process, as an unprivileged user when we are root
// (root writes into a read-only directory anyway), and returns its result.
bool run_unprivileged(const std::function<bool()>& fn) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (::geteuid() == 0 && (::setgid(65534) != 0 || ::setuid(65534) != 0)) ::_exit(3);
    ::_exit(fn() ? 0 : 1);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) && WEXITSTATUS(status) == 0;
}

TEST_F(Files, ConcurrentWritersOfOneFileEachWriteWholeAndLeaveNoTemporary) {
  // 8 threads replace the same file 50 times each, as two requests of a
  // daemon might: with one temporary name per process they would write
  // into each other's temporary and rename it away under each other.
  const fs::path target = dir_ / "summary.json";
  constexpr int kThreads = 8, kWrites = 50;
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      for (int k = 0; k < kWrites; ++k) {
        const std::string text(1000 + 100 * t, static_cast<char>('a' + t));
        if (!write_text_atomic(target, text).ok()) ++failures;
      }
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(failures.load(), 0);
  const std::string got = slurp(target);
  ASSERT_FALSE(got.empty());
  const int t = got[0] - 'a';
  ASSERT_GE(t, 0);
  ASSERT_LT(t, kThreads);
  EXPECT_EQ(got, std::string(1000 + 100 * t, got[0])) << "the file mixes two writers";
  EXPECT_EQ(names(), std::set<std::string>{"summary.json"});
}

TEST_F(Files, ReplacedDirectoryIsNeverMissing) {
  // A reader polls the result directory while it is replaced 200 times:
  // at every moment it must find a complete result there.
  const fs::path target = dir_ / "result";
  auto fill = [](int k) {
    return [k](const fs::path& tmp) -> Status {
      PMD_TRY(write_text_atomic(tmp / "a.txt", std::to_string(k)));
      return write_text_atomic(tmp / "summary.json", std::to_string(k));
    };
  };
  ASSERT_TRUE(write_directory_atomic(target, fill(-1)).ok());
  std::atomic<bool> done{false};
  std::atomic<int> missing{0}, reads{0};
  std::thread reader([&] {
    while (!done.load()) {
      struct stat st {};
      if (::stat((target / "summary.json").c_str(), &st) != 0) ++missing;
      ++reads;
    }
  });
  int failures = 0;
  for (int k = 0; k < 200; ++k)
    if (!write_directory_atomic(target, fill(k)).ok()) ++failures;
  done = true;
  reader.join();
  EXPECT_EQ(failures, 0);
  EXPECT_GT(reads.load(), 0);
  EXPECT_EQ(missing.load(), 0) << "the result directory was missing during a replace";
  EXPECT_EQ(slurp(target / "summary.json"), "199");
  EXPECT_EQ(slurp(target / "a.txt"), "199");
  EXPECT_EQ(names(), std::set<std::string>{"result"});
}

TEST_F(Files, ConcurrentDirectoryWritersLeaveOneCompleteResult) {
  const fs::path target = dir_ / "result";
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      for (int k = 0; k < 20; ++k) {
        const Status s = write_directory_atomic(target, [&](const fs::path& tmp) -> Status {
          PMD_TRY(write_text_atomic(tmp / "a.txt", std::to_string(t)));
          return write_text_atomic(tmp / "b.txt", std::to_string(t));
        });
        if (!s.ok()) ++failures;
      }
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_EQ(slurp(target / "a.txt"), slurp(target / "b.txt")) << "files of two writers in one result";
  EXPECT_EQ(names(), std::set<std::string>{"result"});
}

TEST_F(Files, FailedFillLeavesTheOldDirectoryAndNoTemporary) {
  const fs::path target = dir_ / "result";
  ASSERT_TRUE(write_directory_atomic(target, [](const fs::path& tmp) { return write_text_atomic(tmp / "a", "old"); }).ok());
  const Status s = write_directory_atomic(target, [](const fs::path& tmp) -> Status {
    PMD_TRY(write_text_atomic(tmp / "a", "new"));
    return Error{ErrorCode::kNumerical, "solver", "failed"};
  });
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "solver");
  EXPECT_EQ(slurp(target / "a"), "old");
  EXPECT_EQ(names(), std::set<std::string>{"result"});
}

TEST_F(Files, FailedWritesCloseTheirDescriptorAndRemoveTheTemporary) {
  const int before = open_descriptors();
  // rename fails: the target is a directory.
  fs::create_directories(dir_ / "is_a_dir");
  Status s = write_text_atomic(dir_ / "is_a_dir", "x");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kIo);
  EXPECT_EQ(s.error().field, (dir_ / "is_a_dir").string());
  // write fails: a file-size limit makes write() return EFBIG.
  struct rlimit old {};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &old), 0);
  struct rlimit small = old;
  small.rlim_cur = 4096;
  ::signal(SIGXFSZ, SIG_IGN);
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  s = write_text_atomic(dir_ / "big.bin", std::string(100000, 'x'));
  ::setrlimit(RLIMIT_FSIZE, &old);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().reason.find("write failed"), std::string::npos) << s.error().message();
  EXPECT_NE(s.error().reason.find(std::strerror(EFBIG)), std::string::npos) << s.error().message();
  // The parent does not exist: open fails.
  s = write_text_atomic(dir_ / "no" / "such" / "file", "x");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(open_descriptors(), before) << "a failed write leaked a descriptor";
  EXPECT_EQ(names(), (std::set<std::string>{"is_a_dir"}));
}

TEST_F(Files, ReadOnlyDirectoryIsRefusedEvenWhenRunAsRoot) {
  // As root the child drops to nobody, for whom the directory is read-only.
  const fs::path ro = dir_ / "readonly";
  fs::create_directories(ro);
  ::chmod(dir_.c_str(), 0755);
  ::chmod(ro.c_str(), 0555);
  const bool refused = run_unprivileged([&] {
    const Status f = write_text_atomic(ro / "h.txt", "x");
    const Status d = write_directory_atomic(ro / "result", [](const fs::path& tmp) {
      return write_text_atomic(tmp / "a", "x");
    });
    return !f.ok() && f.error().code == ErrorCode::kIo && f.error().field == (ro / "h.txt").string() &&
           !d.ok() && d.error().field == (ro / "result").string();
  });
  EXPECT_TRUE(refused) << "a write into a read-only directory was not refused with the path named";
  EXPECT_TRUE(fs::is_empty(ro)) << "a refused write left something behind";
}

TEST(ErrnoText, IsTheSystemTextFromAnyThread) {
  const std::string enoent = errno_text(ENOENT), eacces = errno_text(EACCES);
  EXPECT_EQ(enoent, std::strerror(ENOENT));
  EXPECT_EQ(eacces, std::strerror(EACCES));
  std::atomic<int> wrong{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      for (int k = 0; k < 2000; ++k)
        if (errno_text(t % 2 ? ENOENT : EACCES) != (t % 2 ? enoent : eacces)) ++wrong;
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(wrong.load(), 0);
}

}  // namespace
}  // namespace pmd
