// pmdd's gRPC service under load (docs/performance.md "API"), against
// baselines measured in the same run:
//  - fetching a 601 x 601 float32 map (RAW_F32LE) over the Unix socket and
//    loopback TCP, against a memcpy of its 1.4 MB;
//  - bulk transfer of the raw frames (FetchFrames), MB/s;
//  - GetStatus round trips: alone, and with 64 clients connected, each
//    holding an event stream, during a measurement (p50, p99); the 64 run
//    in this process at normal priority, or in a process of their own in
//    the idle class (`apart:1`), which stands for clients on other hosts:
//    the tool then pays only its own side of their streams;
//  - the measurement's capture time with and without those 64 clients.
// One simulated tool for the whole run; two measurements are made first.
#include <benchmark/benchmark.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string_view>
#include <thread>

#include <grpc/grpc.h>
#include <grpcpp/create_channel.h>
#include <nlohmann/json.hpp>

#include "api/server.hpp"
#include "pmd/v1/measurements.grpc.pb.h"
#include "pmd/v1/recipes.grpc.pb.h"
#include "pmd/v1/tool.grpc.pb.h"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace pmd;

struct Tool {
  fs::path dir;
  std::unique_ptr<controller::Controller> controller;
  std::unique_ptr<api::ApiServer> server;
  api::Tokens tokens;
  std::int64_t with_frames = 0;  // a done measurement that kept its frames
  std::string error;

  Tool() {
    grpc_init();
    char tmpl[] = "/tmp/pmd-bench-api-XXXXXX";
    dir = mkdtemp(tmpl);
    controller::ControllerConfig c;
    c.state_dir = dir / "state";
    c.hardware = controller::default_sim_hardware();
    c.hardware["sim"]["vblank_hz"] = 240;
    auto ctl = controller::Controller::create(c);
    if (!ctl.ok()) {
      error = ctl.error().message();
      return;
    }
    controller = std::move(*ctl);
    auto cfg = api::api_config_from_json(nlohmann::json{{"tcp", "127.0.0.1:0"}}, "api", c.state_dir);
    auto srv = api::ApiServer::start(*controller, *cfg);
    if (!srv.ok()) {
      error = srv.error().message();
      return;
    }
    server = std::move(*srv);
    tokens = *api::load_or_create_tokens(c.state_dir / "tokens");
    // The built-in recipe, keeping its frames.
    auto v = controller->store().get_recipe("sim-300");
    auto doc = nlohmann::json::parse(v->json_text);
    doc["name"] = "keep-frames";
    doc["keep_raw_frames"] = true;
    (void)controller->store().put_recipe("keep-frames", doc.dump());
    with_frames = measure("keep-frames");
  }
  ~Tool() {
    server.reset();
    controller.reset();
    std::error_code ec;
    fs::remove_all(dir, ec);
  }

  std::int64_t measure(const std::string& recipe) {
    controller::StartRequest r;
    r.wafer_id = "sim-300-200";
    r.recipe = recipe;
    auto s = controller->start(r);
    if (!s.ok()) {
      error = s.error->message();
      return 0;
    }
    auto m = controller->wait(s.id, 300s);
    if (!m.ok() || m->state != controller::RecordState::kDone) error = "measurement failed";
    return s.id;
  }

  std::string target(bool tcp) const {
    return tcp ? "127.0.0.1:" + std::to_string(server->tcp_port()) : "unix:" + server->unix_socket().string();
  }
  std::shared_ptr<grpc::Channel> channel(bool tcp) const { return connect(target(tcp)); }
  static std::shared_ptr<grpc::Channel> connect(const std::string& target) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // a connection of its own
    args.SetMaxReceiveMessageSize(4 << 20);
    return grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(), args);
  }
  void auth(grpc::ClientContext& c) const {
    c.AddMetadata("authorization", "Bearer " + tokens.of(v1::ROLE_VIEWER));
    c.set_deadline(std::chrono::system_clock::now() + 30s);
  }
};

Tool& tool() {
  static Tool t;
  return t;
}

constexpr std::size_t kMapBytes = 601u * 601u * 4u;

void BM_MemcpyMap(benchmark::State& state) {
  std::vector<char> a(kMapBytes, 1), b(kMapBytes);
  for (auto _ : state) {
    std::memcpy(b.data(), a.data(), kMapBytes);
    benchmark::DoNotOptimize(b.data());
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * kMapBytes));
}
BENCHMARK(BM_MemcpyMap)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_FetchMap(benchmark::State& state) {
  Tool& t = tool();
  if (!t.error.empty()) return state.SkipWithError(t.error.c_str());
  auto stub = v1::Measurements::NewStub(t.channel(state.range(0) == 1));
  v1::FetchMapRequest req;
  req.set_id(t.with_frames);
  req.set_map("height");
  req.set_encoding(v1::MAP_ENCODING_RAW_F32LE);
  std::size_t bytes = 0;
  for (auto _ : state) {
    grpc::ClientContext c;
    t.auth(c);
    auto reader = stub->FetchMap(&c, req);
    v1::FetchMapResponse r;
    std::string got;
    while (reader->Read(&r)) got += r.chunk().data();
    if (!reader->Finish().ok() || got.size() != kMapBytes) return state.SkipWithError("fetch failed");
    bytes += got.size();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(bytes));
  state.SetLabel(state.range(0) == 1 ? "loopback TCP" : "Unix socket");
}
BENCHMARK(BM_FetchMap)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_FetchFrames(benchmark::State& state) {
  Tool& t = tool();
  if (!t.error.empty()) return state.SkipWithError(t.error.c_str());
  auto stub = v1::Measurements::NewStub(t.channel(false));
  v1::FetchFramesRequest req;
  req.set_id(t.with_frames);
  req.set_chunk_bytes(2u << 20);
  std::size_t bytes = 0;
  for (auto _ : state) {
    grpc::ClientContext c;
    t.auth(c);
    auto reader = stub->FetchFrames(&c, req);
    v1::FetchFramesResponse r;
    while (reader->Read(&r)) bytes += r.chunk().data().size();
    if (!reader->Finish().ok()) return state.SkipWithError("fetch failed");
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(bytes));
}
BENCHMARK(BM_FetchFrames)->Unit(benchmark::kMillisecond)->UseRealTime();

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}

// `count` clients, each on a connection of its own (alternately `unix` and
// `tcp`), each holding an event stream that it reads until `stop`.
// `connected` counts those whose stream gave its first event.
std::vector<std::thread> start_watchers(int count, const std::string& unix, const std::string& tcp, const std::string& token,
                                        std::vector<std::unique_ptr<grpc::ClientContext>>& contexts, std::atomic<int>& connected,
                                        const std::atomic<bool>& stop) {
  contexts.resize(static_cast<std::size_t>(count));
  for (auto& c : contexts) c = std::make_unique<grpc::ClientContext>();
  std::vector<std::thread> watchers;
  for (int k = 0; k < count; ++k) {
    watchers.emplace_back([&contexts, &connected, &stop, k, unix, tcp, token] {
      auto stub = v1::Tool::NewStub(Tool::connect(k % 2 == 1 ? tcp : unix));
      auto& c = *contexts[static_cast<std::size_t>(k)];
      c.AddMetadata("authorization", "Bearer " + token);
      auto reader = stub->WatchEvents(&c, v1::WatchEventsRequest());
      v1::Event e;
      if (!reader->Read(&e)) {
        const grpc::Status st = reader->Finish();
        std::cerr << "bench_api: a watcher's stream ended before its first event: " << st.error_code() << " " << st.error_message() << "\n";
        return;
      }
      ++connected;
      while (!stop && reader->Read(&e)) {
      }
      c.TryCancel();
      (void)reader->Finish();
    });
  }
  return watchers;
}

// The watchers in a process of their own: `bench_api --event-watchers N
// UNIX TCP TOKEN` (main() below). It puts itself in the idle class before
// gRPC starts a thread, so every thread of it is idle-class: its CPU is
// what clients on other hosts would not take from the tool. It prints
// "connected" once all N streams are open and ends when its stdin closes.
int run_event_watchers(int count, const std::string& unix, const std::string& tcp, const std::string& token) {
  sched_param none{};
  if (::sched_setscheduler(0, SCHED_IDLE, &none) != 0) std::perror("sched_setscheduler(SCHED_IDLE)");
  grpc_init();
  std::atomic<bool> stop{false};
  std::atomic<int> connected{0};
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  auto watchers = start_watchers(count, unix, tcp, token, contexts, connected, stop);
  for (int i = 0; connected < count && i < 3000; ++i) std::this_thread::sleep_for(10ms);
  if (connected < count) {
    std::cout << "only " << connected << " of " << count << " connected" << std::endl;
    stop = true;
    for (auto& ctx : contexts) ctx->TryCancel();
    for (auto& w : watchers) w.join();
    return 1;
  }
  std::cout << "connected" << std::endl;
  char c;
  while (::read(0, &c, 1) > 0) {
  }
  stop = true;
  for (auto& ctx : contexts) ctx->TryCancel();
  for (auto& w : watchers) w.join();
  return 0;
}

// The parent's side: starts /proc/self/exe --event-watchers and waits for
// its "connected"; the destructor closes its stdin and waits for it.
class WatcherProcess {
 public:
  WatcherProcess(int count, const Tool& t) {
    int in[2], out[2];
    if (::pipe(in) != 0 || ::pipe(out) != 0) return;
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, in[0], 0);
    posix_spawn_file_actions_adddup2(&fa, out[1], 1);
    posix_spawn_file_actions_addclose(&fa, in[1]);
    posix_spawn_file_actions_addclose(&fa, out[0]);
    const std::string n = std::to_string(count), unix = t.target(false), tcp = t.target(true), token = t.tokens.of(v1::ROLE_VIEWER);
    std::string self = fs::read_symlink("/proc/self/exe").string();
    std::vector<char*> argv{self.data(), const_cast<char*>("--event-watchers"), const_cast<char*>(n.c_str()),
                            const_cast<char*>(unix.c_str()), const_cast<char*>(tcp.c_str()), const_cast<char*>(token.c_str()), nullptr};
    const int rc = ::posix_spawn(&pid_, self.c_str(), &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    ::close(in[0]);
    ::close(out[1]);
    stdin_ = in[1];
    if (rc != 0) {
      pid_ = -1;
      ::close(out[0]);
      return;
    }
    std::string line;
    char c;
    while (::read(out[0], &c, 1) == 1 && c != '\n') line += c;
    ::close(out[0]);
    ready_ = line == "connected";
  }
  ~WatcherProcess() {
    if (stdin_ >= 0) ::close(stdin_);
    if (pid_ > 0) {
      int status = 0;
      ::waitpid(pid_, &status, 0);
    }
  }
  bool ready() const { return ready_; }

 private:
  pid_t pid_ = -1;
  int stdin_ = -1;
  bool ready_ = false;
};

// GetStatus round trips while `clients` other connections each hold an
// event stream they read, during a measurement (range 1) or with the tool
// idle (range 0). One iteration is one measurement's worth of round trips
// (or 2000 when idle); counters: p50 and p99 in ms, and the capture's
// seconds from its first to its last frame.
void BM_StatusRoundTrip(benchmark::State& state) {
  Tool& t = tool();
  if (!t.error.empty()) return state.SkipWithError(t.error.c_str());
  const int clients = static_cast<int>(state.range(0));
  const bool measuring = state.range(1) == 1;
  const bool apart = state.range(2) == 1;
  std::atomic<bool> stop{false};
  std::atomic<int> connected{0};
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::thread> watchers;
  std::unique_ptr<WatcherProcess> process;
  if (apart) {
    process = std::make_unique<WatcherProcess>(clients, t);
    if (!process->ready()) return state.SkipWithError("the watchers' process did not connect");
  } else {
    watchers = start_watchers(clients, t.target(false), t.target(true), t.tokens.of(v1::ROLE_VIEWER), contexts, connected, stop);
    for (int i = 0; connected < clients && i < 3000; ++i) std::this_thread::sleep_for(10ms);
    if (connected < clients) {
      stop = true;
      for (auto& c : contexts) c->TryCancel();
      for (auto& w : watchers) w.join();
      return state.SkipWithError("not every watcher's stream opened within 30 s (see the message above)");
    }
  }
  auto stub = v1::Tool::NewStub(t.channel(false));
  std::vector<double> ms;
  double capture_s = 0;
  for (auto _ : state) {
    std::shared_ptr<controller::Subscription> sub;
    std::int64_t id = 0;
    if (measuring) {
      sub = t.controller->subscribe(4096);
      controller::StartRequest r;
      r.wafer_id = "sim-300-200";
      auto s = t.controller->start(r);
      if (!s.ok()) return state.SkipWithError(s.error->message().c_str());
      id = s.id;
    }
    for (int n = 0;; ++n) {
      if (!measuring && n == 2000) break;
      if (measuring && t.controller->store().get(id)->state != controller::RecordState::kRunning) break;
      grpc::ClientContext c;
      t.auth(c);
      v1::GetStatusResponse r;
      const auto t0 = std::chrono::steady_clock::now();
      if (!stub->GetStatus(&c, v1::GetStatusRequest(), &r).ok()) return state.SkipWithError("status failed");
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      if (measuring) std::this_thread::sleep_for(5ms);
    }
    if (measuring) {
      (void)t.controller->wait(id, 300s);
      std::optional<std::chrono::system_clock::time_point> first, last;
      while (auto e = sub->next(0ms)) {
        if (e->type != controller::Event::Type::kProgress || e->measurement_id != id) continue;
        if (e->step.rfind("capture 1/", 0) == 0) first = e->time;
        if (e->step.rfind("capture ", 0) == 0) last = e->time;
      }
      if (first && last) capture_s += std::chrono::duration<double>(*last - *first).count();
    }
  }
  stop = true;
  for (auto& c : contexts)
    if (c) c->TryCancel();
  for (auto& w : watchers) w.join();
  process.reset();
  state.counters["p50_ms"] = percentile(ms, 0.50);
  state.counters["p99_ms"] = percentile(ms, 0.99);
  state.counters["round_trips"] = static_cast<double>(ms.size());
  if (measuring) state.counters["capture_s"] = capture_s / static_cast<double>(state.iterations());
}
BENCHMARK(BM_StatusRoundTrip)
    ->Args({0, 0, 0})
    ->Args({0, 1, 0})
    ->Args({64, 1, 0})
    ->Args({64, 1, 1})
    ->ArgNames({"clients", "measuring", "apart"})
    ->Iterations(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  if (argc == 6 && std::string_view(argv[1]) == "--event-watchers")
    return run_event_watchers(std::atoi(argv[2]), argv[3], argv[4], argv[5]);
  // Not pmdd's memory policy (controller/allocator.hpp), unlike the other
  // benchmarks: under it (mmap threshold 1 MiB) every FetchMap of a 601 x
  // 601 map maps and faults its buffers afresh, and takes twice as long
  // (17.6 against 8.1 ms, 2026-12-25); the guard's fetch ratio is
  // documented without it. An open finding (docs/performance.md).
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
