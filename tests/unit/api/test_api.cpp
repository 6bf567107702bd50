// pmdd's gRPC service (firmware/api) on the simulated tool, through real
// gRPC channels over its Unix socket (and loopback TCP): access by token
// and role for every method, the slow-down of wrong tokens, the audit log,
// a live pre/post session whose maps are compared with the store's files
// bit for bit, a fetch resumed from its offset, and the bad inputs the
// API refuses, after each of which the daemon still serves.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <google/protobuf/descriptor.h>
#include <grpc/grpc.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/security/credentials.h>
#include <nlohmann/json.hpp>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include "controller/daemon_log.hpp"

#include "api/server.hpp"
#include "dataset/images.hpp"
#include "json/json_fields.hpp"
#include "must.hpp"
#include "pipeline/result_io.hpp"
#include "pmd/protocol/crc32c.hpp"
#include "pmd/protocol/errors.hpp"
#include "pmd/v1/calibration.grpc.pb.h"
#include "pmd/v1/config.grpc.pb.h"
#include "pmd/v1/measurements.grpc.pb.h"
#include "pmd/v1/recipes.grpc.pb.h"
#include "pmd/v1/tool.grpc.pb.h"

namespace pmd::api {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using test::must;

std::string read_file(const fs::path& p) { return must(read_text(p), "read " + p.string()); }

// Every call has a deadline, as SPEC.md asks of clients.
void deadline(grpc::ClientContext& c, std::chrono::milliseconds d = 10s) { c.set_deadline(std::chrono::system_clock::now() + d); }

class ApiOnSimTool : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    static const bool held = (grpc_init(), true);  // see server.cpp: no 10 s teardown per test
    (void)held;
  }

  void SetUp() override { start(FailurePolicy{1000, 0ms, 0ms}); }

  void start(FailurePolicy policy, const std::string& tcp = "") {
    char tmpl[] = "/tmp/pmd-api-XXXXXX";  // a socket path is at most 107 bytes
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    controller::ControllerConfig c;
    c.state_dir = dir_ / "state";
    c.hardware = controller::default_sim_hardware();
    c.hardware["sim"]["vblank_hz"] = 240;
    controller_ = must(controller::Controller::create(c), "controller");
    ApiConfig a = must(api_config_from_json(nlohmann::json{{"tcp", tcp}}, "api", c.state_dir), "api config");
    a.failures = policy;
    server_ = must(ApiServer::start(*controller_, a), "api server");
    tokens_ = must(load_or_create_tokens(c.state_dir / "tokens"), "tokens");
    channel_ = grpc::CreateChannel("unix:" + server_->unix_socket().string(), grpc::InsecureChannelCredentials());
  }

  void TearDown() override {
    server_.reset();
    controller_.reset();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  // A context with the token of `role` (none for ROLE_PUBLIC) and a deadline.
  std::unique_ptr<grpc::ClientContext> as(v1::Role role, std::chrono::milliseconds d = 10s) {
    auto c = std::make_unique<grpc::ClientContext>();
    deadline(*c, d);
    if (role != v1::ROLE_PUBLIC) c->AddMetadata("authorization", "Bearer " + tokens_.of(role));
    return c;
  }

  fs::path state() const { return dir_ / "state"; }

  fs::path dir_;
  std::unique_ptr<controller::Controller> controller_;
  std::unique_ptr<ApiServer> server_;
  Tokens tokens_;
  std::shared_ptr<grpc::Channel> channel_;
};

// One call of any method with an empty request, through gRPC's generic
// stub: the status the server answers (the request's content does not
// matter to the access check, which comes first).
grpc::Status raw_call(grpc::Channel& channel, const std::string& path, const std::string& authorization) {
  grpc::GenericStub stub(std::shared_ptr<grpc::Channel>(&channel, [](grpc::Channel*) {}));
  grpc::CompletionQueue cq;
  grpc::ClientContext ctx;
  // Short: a stream the caller may read (WatchEvents) never ends by itself.
  deadline(ctx, 2s);
  if (!authorization.empty()) ctx.AddMetadata("authorization", authorization);
  auto call = stub.PrepareCall(&ctx, path, &cq);
  void* tag = nullptr;
  bool ok = false;
  call->StartCall(reinterpret_cast<void*>(1));
  cq.Next(&tag, &ok);
  grpc::ByteBuffer empty;
  grpc::Slice none;
  empty = grpc::ByteBuffer(&none, 1);
  call->Write(empty, reinterpret_cast<void*>(2));
  cq.Next(&tag, &ok);
  call->WritesDone(reinterpret_cast<void*>(3));
  cq.Next(&tag, &ok);
  // Every answer is read before Finish (gRPC's rule for a client); a
  // stream that never ends ends at the deadline.
  grpc::ByteBuffer answer;
  do {
    call->Read(&answer, reinterpret_cast<void*>(4));
    cq.Next(&tag, &ok);
  } while (ok);
  grpc::Status status;
  call->Finish(&status, reinterpret_cast<void*>(5));
  cq.Next(&tag, &ok);
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
  return status;
}

std::vector<const google::protobuf::MethodDescriptor*> every_method() {
  std::vector<const google::protobuf::MethodDescriptor*> out;
  for (const char* s : {"pmd.v1.Tool", "pmd.v1.Recipes", "pmd.v1.Measurements", "pmd.v1.Calibration", "pmd.v1.Config"}) {
    const auto* sd = google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(s);
    for (int i = 0; i < sd->method_count(); ++i) out.push_back(sd->method(i));
  }
  return out;
}

std::string path_of(const google::protobuf::MethodDescriptor& m) { return "/" + m.service()->full_name() + "/" + m.name(); }

// A config made in code is held to the file's rule: no TCP beyond
// loopback without TLS.
TEST_F(ApiOnSimTool, ACodeMadeConfigBeyondLoopbackWithoutTlsIsRefused) {
  ApiConfig a;
  a.unix_socket.clear();
  a.tcp = "0.0.0.0:0";
  a.tls.enabled = false;
  a.tokens_file = dir_ / "state" / "tokens";
  a.audit_log = dir_ / "state" / "audit.log";
  auto s = ApiServer::start(*controller_, a);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().field, "api.tls") << s.error().message();
}

// tls.hpp on its own: made once (key 0600 in a 0700 directory), read back
// with the same fingerprint, which is the certificate's.
TEST(TlsIdentity, MadeOnceAndReadBack) {
  char tmpl[] = "/tmp/pmd-tls-XXXXXX";
  ASSERT_NE(mkdtemp(tmpl), nullptr);
  const fs::path dir = tmpl;
  TlsConfig c;
  c.enabled = true;
  c.cert_file = dir / "tls" / "cert.pem";
  c.key_file = dir / "tls" / "key.pem";
  const TlsIdentity first = must(load_or_create_tls_identity(c, "pmd-sim"), "first");
  EXPECT_TRUE(first.created);
  EXPECT_EQ(first.fingerprint.size(), 95u) << first.fingerprint;
  EXPECT_EQ(must(certificate_fingerprint(first.cert_pem), "fingerprint"), first.fingerprint);
  struct stat st{};
  ASSERT_EQ(::stat(c.key_file.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0600u);
  ASSERT_EQ(::stat((dir / "tls").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0700u);
  const TlsIdentity again = must(load_or_create_tls_identity(c, "pmd-sim"), "again");
  EXPECT_FALSE(again.created);
  EXPECT_EQ(again.fingerprint, first.fingerprint);
  EXPECT_EQ(again.cert_pem, first.cert_pem);

  // A certificate without its key is not replaced (clients pinned it).
  fs::remove(c.key_file);
  auto lost = load_or_create_tls_identity(c, "pmd-sim");
  ASSERT_FALSE(lost.ok());
  EXPECT_EQ(lost.error().field, "api.tls.key") << lost.error().message();
  fs::remove_all(dir);
}

TEST_F(ApiOnSimTool, EveryCallButGetInfoRefusesNoTokenAndAWrongOne) {
  const auto methods = every_method();
  ASSERT_EQ(methods.size(), 25u);
  for (const auto* m : methods) {
    SCOPED_TRACE(m->full_name());
    for (const std::string& auth : {std::string(), std::string("Bearer not-a-token-of-this-tool"), std::string("Basic xyz")}) {
      const grpc::Status s = raw_call(*channel_, path_of(*m), auth);
      if (m->full_name() == "pmd.v1.Tool.GetInfo") {
        EXPECT_TRUE(s.ok()) << s.error_message();
        continue;
      }
      EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << s.error_message();
      auto d = protocol::error_detail(s);
      ASSERT_TRUE(d.has_value());
      EXPECT_EQ(d->field(), "authorization");
      EXPECT_EQ(d->code(), 0u);
    }
  }
}

TEST_F(ApiOnSimTool, EachRoleMayCallWhatItsLeastRoleAllowsAndNoMore) {
  // Every method with every role's token: refused PERMISSION_DENIED exactly
  // when the role is below the method's (pmd.v1.min_role); above it the
  // access check passes (the empty request may then be refused for its
  // content, or the method be UNIMPLEMENTED, which is not an access answer).
  for (const auto* m : every_method()) {
    SCOPED_TRACE(m->full_name());
    const v1::Role need = min_role(*m);
    for (v1::Role r : {v1::ROLE_VIEWER, v1::ROLE_OPERATOR, v1::ROLE_ENGINEER, v1::ROLE_ADMIN}) {
      // Start and Verify would measure: their empty request is refused by
      // its wafer id, after the access check.
      const grpc::Status s = raw_call(*channel_, path_of(*m), "Bearer " + tokens_.of(r));
      if (r < need) {
        EXPECT_EQ(s.error_code(), grpc::StatusCode::PERMISSION_DENIED) << role_name(r) << ": " << s.error_message();
      } else {
        EXPECT_NE(s.error_code(), grpc::StatusCode::PERMISSION_DENIED) << role_name(r);
        EXPECT_NE(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << role_name(r);
      }
    }
  }
}

TEST_F(ApiOnSimTool, RefusalsAreLoggedAndChangesAudited) {
  std::ostringstream log;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(log);
  controller::configure_logging(controller::LogConfig{}, sink);

  auto recipes = v1::Recipes::NewStub(channel_);
  v1::GetRecipeRequest get;
  get.set_name("sim-300");
  v1::GetRecipeResponse got;
  ASSERT_TRUE(recipes->Get(as(v1::ROLE_VIEWER).get(), get, &got).ok());
  auto doc = nlohmann::json::parse(got.recipe().json());
  doc["name"] = "audited";
  v1::PutRecipeRequest put;
  put.set_json(doc.dump());
  v1::PutRecipeResponse put_out;
  // A viewer and an operator may not; an engineer may.
  EXPECT_EQ(recipes->Put(as(v1::ROLE_VIEWER).get(), put, &put_out).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(recipes->Put(as(v1::ROLE_OPERATOR).get(), put, &put_out).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  ASSERT_TRUE(recipes->Put(as(v1::ROLE_ENGINEER).get(), put, &put_out).ok());
  EXPECT_EQ(put_out.version(), 1u);
  EXPECT_TRUE(put_out.created());
  v1::DeleteRecipeRequest del;
  del.set_name("audited");
  v1::DeleteRecipeResponse del_out;
  ASSERT_TRUE(recipes->Delete(as(v1::ROLE_ADMIN).get(), del, &del_out).ok());
  // An operator may not change the calibration.
  auto cal = v1::Calibration::NewStub(channel_);
  v1::ActivateCalibrationResponse act;
  EXPECT_EQ(cal->Activate(as(v1::ROLE_OPERATOR).get(), v1::ActivateCalibrationRequest(), &act).error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
  controller::configure_logging(controller::LogConfig{});

  // Every refused call in the log, by method and client.
  const std::string text = log.str();
  std::size_t refused = 0;
  for (std::size_t at = 0; (at = text.find("refused for unix:", at)) != std::string::npos; ++at) ++refused;
  EXPECT_EQ(refused, 3u) << text;
  EXPECT_NE(text.find("pmd.v1.Recipes.Put refused"), std::string::npos) << text;
  EXPECT_NE(text.find("pmd.v1.Calibration.Activate refused"), std::string::npos) << text;
  // Every change in the audit log, with the role and the client.
  std::vector<nlohmann::json> lines;
  std::istringstream audit(read_file(state() / "audit.log"));
  for (std::string l; std::getline(audit, l);) lines.push_back(nlohmann::json::parse(l));
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0]["method"], "Recipes.Put");
  EXPECT_EQ(lines[0]["role"], "engineer");
  EXPECT_EQ(lines[0]["target"], "audited v1");
  EXPECT_EQ(lines[0]["outcome"], "stored");
  EXPECT_EQ(lines[1]["method"], "Recipes.Delete");
  EXPECT_EQ(lines[1]["role"], "admin");
  EXPECT_TRUE(lines[1]["client"].get<std::string>().rfind("unix:", 0) == 0) << lines[1];
  struct stat st{};
  ASSERT_EQ(::stat((state() / "audit.log").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
}

TEST_F(ApiOnSimTool, TenWrongTokensInARowAreSlowedDownAndAGoodOneIsNot) {
  TearDown();
  // The daemon's rule (5 free, then doubling) with a first delay of 400 ms
  // instead of 100 ms, so that "answered at once" (< 300 ms) and "delayed"
  // (>= 400 ms) stay apart on a loaded CI machine.
  start(FailurePolicy{5, 400ms, 3200ms});
  auto tool = v1::Tool::NewStub(channel_);
  std::vector<double> ms;
  for (int i = 0; i < 10; ++i) {
    grpc::ClientContext c;
    deadline(c, 20s);
    c.AddMetadata("authorization", "Bearer guess-number-" + std::to_string(i));
    v1::GetStatusResponse r;
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(tool->GetStatus(&c, v1::GetStatusRequest(), &r).error_code(), grpc::StatusCode::UNAUTHENTICATED);
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  // Five answered at once, then 400, 800, 1600, 3200, 3200 ms.
  for (int i = 0; i < 5; ++i) EXPECT_LT(ms[static_cast<std::size_t>(i)], 300.0) << i;
  EXPECT_GE(ms[5], 400.0);
  EXPECT_GE(ms[7], 1600.0);
  EXPECT_GE(ms[9], 3200.0);
  const auto t0 = std::chrono::steady_clock::now();
  v1::GetStatusResponse r;
  EXPECT_TRUE(tool->GetStatus(as(v1::ROLE_VIEWER).get(), v1::GetStatusRequest(), &r).ok());
  const double good_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(good_ms, 300.0);
}

// 64 clients, each on a connection of its own holding an event stream,
// read by one client thread (gRPC's async API): each stream sees the whole
// measurement, event by event in the bus's order with none lost; a stop
// of the API ends each UNAVAILABLE.
TEST_F(ApiOnSimTool, SixtyFourEventStreamsEachSeeTheWholeMeasurementAndEndAtAStop) {
  constexpr int kStreams = 64;
  auto tool = v1::Tool::NewStub(channel_);
  {  // the channel connected and the server's pools started
    v1::GetStatusResponse r;
    ASSERT_TRUE(tool->GetStatus(as(v1::ROLE_VIEWER).get(), v1::GetStatusRequest(), &r).ok());
  }
  struct Watcher {
    grpc::ClientContext ctx;
    v1::Event event;
    std::unique_ptr<grpc::ClientAsyncReader<v1::Event>> reader;
    std::vector<v1::Event> got;
    grpc::Status status;
    bool first = false, finished = false;
  };
  std::vector<std::unique_ptr<Watcher>> ws;
  grpc::CompletionQueue cq;
  enum Op : std::uintptr_t { kStart, kRead, kFinish };
  auto tag = [](std::size_t i, Op op) { return reinterpret_cast<void*>(i * 4 + op); };
  // 64 clients: a connection each (pmdd serves at most 32 streams on one).
  std::vector<std::unique_ptr<v1::Tool::Stub>> stubs;
  for (std::size_t i = 0; i < kStreams; ++i) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    stubs.push_back(v1::Tool::NewStub(
        grpc::CreateCustomChannel("unix:" + server_->unix_socket().string(), grpc::InsecureChannelCredentials(), args)));
    auto w = std::make_unique<Watcher>();
    w->ctx.AddMetadata("authorization", "Bearer " + tokens_.of(v1::ROLE_VIEWER));
    deadline(w->ctx, 120s);
    w->reader = stubs.back()->AsyncWatchEvents(&w->ctx, v1::WatchEventsRequest(), &cq, tag(i, kStart));
    ws.push_back(std::move(w));
  }
  std::mutex mu;
  std::condition_variable cv;
  std::thread pump([&] {
    void* t = nullptr;
    bool ok = false;
    while (cq.Next(&t, &ok)) {
      const auto v = reinterpret_cast<std::uintptr_t>(t);
      Watcher& w = *ws[v / 4];
      std::lock_guard lock(mu);
      switch (static_cast<Op>(v % 4)) {
        case kStart:
          if (ok) {
            w.reader->Read(&w.event, tag(v / 4, kRead));
          } else {
            w.reader->Finish(&w.status, tag(v / 4, kFinish));
          }
          break;
        case kRead:
          if (ok) {
            w.first = true;
            w.got.push_back(w.event);
            w.reader->Read(&w.event, tag(v / 4, kRead));
          } else {
            w.reader->Finish(&w.status, tag(v / 4, kFinish));
          }
          break;
        case kFinish: w.finished = true; break;
      }
      cv.notify_all();
    }
  });
  auto all = [&](auto pred) {
    std::unique_lock lock(mu);
    return cv.wait_for(lock, 60s, [&] { return std::all_of(ws.begin(), ws.end(), [&](const auto& w) { return pred(*w); }); });
  };
  const bool opened = all([](const Watcher& w) { return w.first || w.finished; });
  std::size_t first = 0, finished = 0;
  {
    std::lock_guard lock(mu);
    for (const auto& w : ws) {
      first += w->first ? 1 : 0;
      finished += w->finished ? 1 : 0;
      if (w->finished && !w->first) ADD_FAILURE() << "a stream ended before its first event: " << w->status.error_message();
    }
  }
  EXPECT_TRUE(opened) << first << " of " << kStreams << " streams gave their first event, " << finished << " ended";
  if (!opened || first < kStreams) {
    for (auto& w : ws) w->ctx.TryCancel();
    all([](const Watcher& w) { return w.finished; });
    cq.Shutdown();
    pump.join();
    return;
  }

  controller::StartRequest r;
  r.wafer_id = "sim-300-200";
  const auto started = controller_->start(r);
  ASSERT_TRUE(started.ok());
  ASSERT_EQ(must(controller_->wait(started.id, 300s), "measurement").state, controller::RecordState::kDone);
  const auto saw_done = [&](const Watcher& w) {
    return std::any_of(w.got.begin(), w.got.end(), [&](const v1::Event& e) {
      return e.type() == v1::EVENT_TYPE_RESULT && e.measurement_id() == started.id;
    });
  };
  ASSERT_TRUE(all(saw_done));
  {
    std::lock_guard lock(mu);
    // Each stream's events after its first (the state when it opened) up
    // to the measurement's result; later ones may be on their way.
    const auto until_result = [&](const std::vector<v1::Event>& got) {
      std::vector<v1::Event> out;
      for (std::size_t k = 1; k < got.size(); ++k) {
        out.push_back(got[k]);
        if (got[k].type() == v1::EVENT_TYPE_RESULT && got[k].measurement_id() == started.id) break;
      }
      return out;
    };
    const auto reference = until_result(ws.front()->got);
    EXPECT_GT(reference.size(), 48u) << "the capture's progress events at least";
    for (const auto& w : ws) {
      // The same events in the same order, none lost: each stream's queue
      // holds 256 and this client reads them all.
      const auto got = until_result(w->got);
      ASSERT_EQ(got.size(), reference.size());
      for (std::size_t k = 0; k < got.size(); ++k) {
        EXPECT_NE(got[k].type(), v1::EVENT_TYPE_LOST);
        EXPECT_EQ(got[k].type(), reference[k].type()) << k;
        EXPECT_EQ(got[k].step(), reference[k].step()) << k;
        EXPECT_EQ(got[k].state(), reference[k].state()) << k;
      }
    }
  }
  // Stopping pmdd's API ends every stream UNAVAILABLE (SPEC.md: retry
  // when it is back): "pmdd is stopping" from the handler, or, for a
  // stream whose answer races the connection's close under load, the
  // transport's own words ("Broken pipe" seen here), as SPEC.md allows a
  // closed stream for transport errors.
  server_.reset();
  ASSERT_TRUE(all([](const Watcher& w) { return w.finished; }));
  cq.Shutdown();
  pump.join();
  for (const auto& w : ws) EXPECT_EQ(w->status.error_code(), grpc::StatusCode::UNAVAILABLE) << w->status.error_message();
}

// A refused WatchEvents is slowed down like any refused call, and a good
// caller is answered meanwhile.
TEST_F(ApiOnSimTool, ARefusedEventStreamIsSlowedDownAndOthersAreAnsweredMeanwhile) {
  TearDown();
  start(FailurePolicy{0, 1500ms, 1500ms});
  auto tool = v1::Tool::NewStub(channel_);
  std::atomic<double> refused_ms{0};
  grpc::Status refused;
  std::thread bad([&] {
    grpc::ClientContext c;
    deadline(c, 20s);
    c.AddMetadata("authorization", "Bearer not-a-token");
    const auto t0 = std::chrono::steady_clock::now();
    auto reader = tool->WatchEvents(&c, v1::WatchEventsRequest());
    v1::Event e;
    EXPECT_FALSE(reader->Read(&e));
    refused = reader->Finish();
    refused_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  });
  std::this_thread::sleep_for(200ms);  // the refusal is waiting now
  for (int i = 0; i < 5; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    v1::GetStatusResponse r;
    EXPECT_TRUE(tool->GetStatus(as(v1::ROLE_VIEWER).get(), v1::GetStatusRequest(), &r).ok());
    const double good_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_LT(good_ms, 300.0);
  }
  bad.join();
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::UNAUTHENTICATED) << refused.error_message();
  EXPECT_GE(refused_ms.load(), 1500.0);
}

TEST(ApiTokens, AFileOthersCanReadOrAMalformedOneIsRefusedByName) {
  char tmpl[] = "/tmp/pmd-tokens-XXXXXX";
  ASSERT_NE(mkdtemp(tmpl), nullptr);
  const fs::path dir = tmpl, file = dir / "tokens";
  // Made on first start: 0600, one token per role, and read back the same.
  const Tokens made = must(load_or_create_tokens(file), "create");
  struct stat st{};
  ASSERT_EQ(::stat(file.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  EXPECT_EQ(made.by_token.size(), 4u);
  EXPECT_EQ(must(load_or_create_tokens(file), "reread").by_token, made.by_token);
  ::chmod(file.c_str(), 0644);
  auto r = load_or_create_tokens(file);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().field, file.string());
  EXPECT_NE(r.error().reason.find("0644"), std::string::npos) << r.error().reason;
  EXPECT_NE(r.error().reason.find("chmod 600"), std::string::npos) << r.error().reason;
  struct Case {
    const char* text;
    const char* reason;
  };
  const Case cases[] = {
      {"viewer 0123456789abcdef0123\nsuperuser 0123456789abcdef0124\n", "unknown role \"superuser\""},
      {"viewer short\n", "at least 16 characters"},
      {"viewer 0123456789abcdef0123\n", "no token for operator"},
      {"viewer 0123456789abcdef0123\nviewer 0123456789abcdef0124\n", "a second token for viewer"},
  };
  for (const Case& c : cases) {
    std::ofstream(file) << c.text;
    ::chmod(file.c_str(), 0600);
    auto e = load_or_create_tokens(file);
    ASSERT_FALSE(e.ok()) << c.text;
    EXPECT_NE(e.error().reason.find(c.reason), std::string::npos) << e.error().message();
    EXPECT_EQ(e.error().field.rfind(file.string(), 0), 0u) << e.error().message();
  }
  fs::remove_all(dir);
}

TEST(ApiConfigJson, BadKeysAndAddressesAreRefusedByName) {
  struct Case {
    nlohmann::json j;
    const char* field;
  };
  const Case cases[] = {
      {{{"tcp", "0.0.0.0:50051"}, {"tls", false}}, "api.tls"},
      {{{"tcp", "10.1.2.3:50051"}, {"tls", false}}, "api.tls"},
      {{{"tls", "on"}}, "api.tls"},
      {{{"tls", {{"cert", "c.pem"}}}}, "api.tls.key"},
      {{{"tls", {{"key", "k.pem"}}}}, "api.tls.cert"},
      {{{"tls", {{"cert", ""}, {"key", "k.pem"}}}}, "api.tls.cert"},
      {{{"tls", {{"cert", "c.pem"}, {"key", "k.pem"}, {"password", "x"}}}}, "api.tls.password"},
      {{{"tcp", "127.0.0.1"}}, "api.tcp"},
      {{{"tcp", "127.0.0.1:99999"}}, "api.tcp"},
      {{{"tcp", 50051}}, "api.tcp"},
      {{{"unix_socket", std::string(200, 'a')}}, "api.unix_socket"},
      {{{"port", 1}}, "api.port"},
  };
  for (const Case& c : cases) {
    auto r = api_config_from_json(c.j, "api", "/tmp");
    ASSERT_FALSE(r.ok()) << c.j;
    EXPECT_EQ(r.error().field, c.field) << r.error().message();
  }
  EXPECT_TRUE(api_config_from_json({{"tcp", "127.0.0.1:0"}}, "api", "/tmp").ok());
  // TLS: on by default beyond loopback, off on loopback unless asked; the
  // default files under <state-dir>/tls, made when absent; a site's own
  // files never made.
  auto wide = api_config_from_json({{"tcp", "0.0.0.0:50051"}}, "api", "/srv/pmdd");
  ASSERT_TRUE(wide.ok()) << wide.error().message();
  EXPECT_TRUE(wide->tls.enabled);
  EXPECT_TRUE(wide->tls.generate);
  EXPECT_EQ(wide->tls.cert_file, "/srv/pmdd/tls/cert.pem");
  EXPECT_EQ(wide->tls.key_file, "/srv/pmdd/tls/key.pem");
  EXPECT_FALSE(api_config_from_json({{"tcp", "127.0.0.1:0"}}, "api", "/tmp")->tls.enabled);
  EXPECT_TRUE(api_config_from_json({{"tcp", "[::1]:0"}, {"tls", true}}, "api", "/tmp")->tls.enabled);
  auto site = api_config_from_json({{"tcp", "0.0.0.0:50051"}, {"tls", {{"cert", "/etc/c.pem"}, {"key", "/etc/k.pem"}}}}, "api", "/tmp");
  ASSERT_TRUE(site.ok()) << site.error().message();
  EXPECT_FALSE(site->tls.generate);
  EXPECT_EQ(site->tls.key_file, "/etc/k.pem");
  EXPECT_TRUE(api_config_from_json({{"tcp", ""}}, "api", "/tmp").ok());
}

// --- a live session

struct Fetched {
  std::string bytes;
  v1::Grid grid;
  std::string unit;
  std::uint32_t object_crc = 0;
  bool last = false;
};

// Reads a FetchMap stream onto `got`, checking each chunk's CRC and that it
// starts where the bytes held end; `stop_after` chunks, then cancels.
grpc::Status fetch_map(v1::Measurements::Stub& stub, std::unique_ptr<grpc::ClientContext> ctx, const v1::FetchMapRequest& req,
                       Fetched& got, int stop_after = 1 << 30) {
  auto reader = stub.FetchMap(ctx.get(), req);
  v1::FetchMapResponse r;
  int n = 0;
  while (reader->Read(&r)) {
    if (r.has_grid()) {
      got.grid = r.grid();
      got.unit = r.unit();
    }
    const v1::Chunk& c = r.chunk();
    EXPECT_EQ(c.offset(), got.bytes.size());
    EXPECT_EQ(c.crc32c(), protocol::crc32c(c.data()));
    got.bytes += c.data();
    got.object_crc = c.object_crc32c();
    got.last = c.last();
    if (++n == stop_after) {
      ctx->TryCancel();
      break;
    }
  }
  return reader->Finish();
}

TEST_F(ApiOnSimTool, PreAndPostOverTheSocketMatchTheStoreBitForBitAndAStalledClientDelaysNothing) {
  auto recipes = v1::Recipes::NewStub(channel_);
  auto meas = v1::Measurements::NewStub(channel_);
  auto tool = v1::Tool::NewStub(channel_);
  // A recipe of our own: the built-in one under another name.
  v1::GetRecipeRequest get;
  get.set_name("sim-300");
  v1::GetRecipeResponse got;
  ASSERT_TRUE(recipes->Get(as(v1::ROLE_VIEWER).get(), get, &got).ok());
  auto doc = nlohmann::json::parse(got.recipe().json());
  doc["name"] = "line-7";
  v1::PutRecipeRequest put;
  put.set_json(doc.dump(2));
  v1::PutRecipeResponse put_out;
  ASSERT_TRUE(recipes->Put(as(v1::ROLE_ENGINEER).get(), put, &put_out).ok());
  ASSERT_TRUE(put_out.created());
  // A retried Put stores nothing; a stale expected version is ABORTED.
  ASSERT_TRUE(recipes->Put(as(v1::ROLE_ENGINEER).get(), put, &put_out).ok());
  EXPECT_FALSE(put_out.created());
  EXPECT_EQ(put_out.version(), 1u);
  put.set_expected_latest_version(0);
  const grpc::Status stale = recipes->Put(as(v1::ROLE_ENGINEER).get(), put, &put_out);
  EXPECT_EQ(stale.error_code(), grpc::StatusCode::ABORTED);
  EXPECT_EQ(protocol::error_detail(stale)->field(), "expected_latest_version");

  // A client that opens an event stream and never reads it.
  grpc::ClientContext stalled;
  stalled.AddMetadata("authorization", "Bearer " + tokens_.of(v1::ROLE_VIEWER));
  auto stalled_reader = tool->WatchEvents(&stalled, v1::WatchEventsRequest());

  std::int64_t ids[2] = {};
  for (int k = 0; k < 2; ++k) {
    v1::StartRequest start;
    start.set_wafer_id("sim-300-200");
    start.set_lot("LOT-A");
    start.set_slot(4);
    start.set_kind(k == 0 ? v1::MEASUREMENT_KIND_PRE : v1::MEASUREMENT_KIND_POST);
    start.set_recipe_name("line-7");
    v1::StartResponse started;
    const grpc::Status s = meas->Start(as(v1::ROLE_OPERATOR).get(), start, &started);
    ASSERT_TRUE(s.ok()) << s.error_message();
    EXPECT_EQ(started.measurement().state(), v1::MEASUREMENT_STATE_RUNNING);
    ids[k] = started.measurement().id();
    // Watch it to the end: progress rises, the last message is final.
    v1::WatchMeasurementRequest w;
    w.set_id(ids[k]);
    auto ctx = as(v1::ROLE_VIEWER, 300s);
    auto reader = meas->Watch(ctx.get(), w);
    v1::MeasurementProgress p, last;
    int messages = 0;
    double highest = 0;
    while (reader->Read(&p)) {
      ++messages;
      highest = std::max(highest, p.progress_percent());
      last = p;
    }
    ASSERT_TRUE(reader->Finish().ok());
    EXPECT_GT(messages, 10);
    EXPECT_GE(highest, 80.0);
    ASSERT_TRUE(last.ended());
    ASSERT_EQ(last.measurement().state(), v1::MEASUREMENT_STATE_DONE) << last.measurement().error_message();
  }
  v1::GetMeasurementRequest gm;
  gm.set_id(ids[1]);
  v1::GetMeasurementResponse post;
  ASSERT_TRUE(meas->Get(as(v1::ROLE_VIEWER).get(), gm, &post).ok());
  ASSERT_TRUE(post.measurement().has_stress_mean_mpa());
  EXPECT_NEAR(post.measurement().stress_mean_mpa(), 200.0, 2.0);
  EXPECT_EQ(post.measurement().pre_id(), ids[0]);
  EXPECT_EQ(post.measurement().kind(), v1::MEASUREMENT_KIND_POST);
  EXPECT_EQ(post.measurement().lot(), "LOT-A");

  // The listing, newest first, a page at a time.
  v1::ListMeasurementsRequest lr;
  lr.mutable_filter()->set_wafer_id("sim-300-200");
  lr.mutable_page()->set_page_size(1);
  v1::ListMeasurementsResponse page1, page2;
  ASSERT_TRUE(meas->List(as(v1::ROLE_VIEWER).get(), lr, &page1).ok());
  ASSERT_EQ(page1.measurements_size(), 1);
  EXPECT_EQ(page1.measurements(0).id(), ids[1]);
  ASSERT_FALSE(page1.next_page_token().empty());
  lr.mutable_page()->set_page_token(page1.next_page_token());
  ASSERT_TRUE(meas->List(as(v1::ROLE_VIEWER).get(), lr, &page2).ok());
  ASSERT_EQ(page2.measurements_size(), 1);
  EXPECT_EQ(page2.measurements(0).id(), ids[0]);
  EXPECT_TRUE(page2.next_page_token().empty());
  lr.mutable_filter()->set_kind(v1::MEASUREMENT_KIND_PRE);  // the token belongs to the other filter
  const grpc::Status foreign = meas->List(as(v1::ROLE_VIEWER).get(), lr, &page2);
  EXPECT_EQ(foreign.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(protocol::error_detail(foreign)->field(), "page.page_token");

  // Every map of the post, as the stored TIFF and as raw values, equal to
  // the store's files bit for bit.
  v1::GetSummaryRequest sr;
  sr.set_id(ids[1]);
  v1::GetSummaryResponse summary;
  ASSERT_TRUE(meas->GetSummary(as(v1::ROLE_VIEWER).get(), sr, &summary).ok());
  EXPECT_FALSE(summary.summary_json().empty());
  std::set<std::string> names;
  for (const auto& m : summary.maps()) names.insert(m.name());
  for (const char* n : {"height", "slope_x", "curvature_x", "mean_curvature", "stress_x", "stress_y", "stress_mean", "height_change"})
    EXPECT_EQ(names.count(n), 1u) << n;
  const fs::path dir = controller_->store().result_dir(ids[1]);
  for (const auto& m : summary.maps()) {
    SCOPED_TRACE(m.name());
    const bool stress = m.name().rfind("stress", 0) == 0 || m.name().find("_change") != std::string::npos;
    const fs::path file = (stress ? dir / "stress" : dir) / (m.name() + ".tif");
    const std::string stored = read_file(file);
    v1::FetchMapRequest fr;
    fr.set_id(ids[1]);
    fr.set_map(m.name());
    Fetched tiff;
    ASSERT_TRUE(fetch_map(*meas, as(v1::ROLE_VIEWER), fr, tiff).ok());
    EXPECT_TRUE(tiff.last);
    EXPECT_TRUE(tiff.bytes == stored);
    EXPECT_EQ(tiff.object_crc, protocol::crc32c(stored));
    EXPECT_EQ(m.tiff_bytes(), stored.size());
    EXPECT_EQ(m.tiff_crc32c(), protocol::crc32c(stored));
    fr.set_encoding(v1::MAP_ENCODING_RAW_F32LE);
    Fetched raw;
    ASSERT_TRUE(fetch_map(*meas, as(v1::ROLE_VIEWER), fr, raw).ok());
    ASSERT_EQ(raw.grid.nx(), 601u);
    ASSERT_EQ(raw.bytes.size(), 4u * raw.grid.nx() * raw.grid.ny());
    const Map map = must(read_map_tiff(file, Grid{raw.grid.x0_mm(), raw.grid.y0_mm(), raw.grid.dx_mm(), raw.grid.dy_mm(),
                                                  static_cast<int>(raw.grid.nx()), static_cast<int>(raw.grid.ny())}),
                         "read " + file.string());
    std::size_t differ = 0;
    for (std::size_t k = 0; k < map.v.size(); ++k) {
      const float want = static_cast<float>(map.v[k]);
      float have;
      std::memcpy(&have, raw.bytes.data() + 4 * k, 4);  // little-endian host
      if (std::memcmp(&want, &have, 4) != 0) ++differ;
    }
    EXPECT_EQ(differ, 0u);
  }

  // GetSummary answers from the sizes and CRCs recorded as the result was
  // made (files.json), not by reading the maps: a map damaged on the disk
  // afterwards keeps its recorded CRC there, so a client comparing it with
  // what a fetch brings sees the damage.
  const auto recorded = must(read_result_file_list(dir), "files.json");
  EXPECT_EQ(recorded.at("stress/stress_mean.tif").crc32c, protocol::crc32c(read_file(dir / "stress" / "stress_mean.tif")));
  EXPECT_EQ(recorded.count("summary.json"), 1u);
  {
    std::string damaged = read_file(dir / "height.tif");
    damaged[damaged.size() / 2] = static_cast<char>(damaged[damaged.size() / 2] ^ 0x5a);
    std::ofstream(dir / "height.tif", std::ios::binary) << damaged;
    v1::GetSummaryResponse again;
    ASSERT_TRUE(meas->GetSummary(as(v1::ROLE_VIEWER).get(), sr, &again).ok());
    for (const auto& m : again.maps())
      if (m.name() == "height") {
        EXPECT_EQ(m.tiff_crc32c(), recorded.at("height.tif").crc32c);
        EXPECT_NE(m.tiff_crc32c(), protocol::crc32c(damaged));
      }
  }

  // A fetch cut after its first chunk resumes from what it holds.
  v1::FetchMapRequest fr;
  fr.set_id(ids[1]);
  fr.set_map("stress_mean");
  fr.set_chunk_bytes(256 * 1024);
  Fetched part;
  const grpc::Status cut = fetch_map(*meas, as(v1::ROLE_VIEWER), fr, part, 1);
  EXPECT_EQ(cut.error_code(), grpc::StatusCode::CANCELLED);
  ASSERT_EQ(part.bytes.size(), 256u * 1024u);
  EXPECT_FALSE(part.last);
  fr.set_offset(part.bytes.size());
  ASSERT_TRUE(fetch_map(*meas, as(v1::ROLE_VIEWER), fr, part).ok());
  EXPECT_TRUE(part.last);
  const std::string whole = read_file(dir / "stress" / "stress_mean.tif");
  EXPECT_TRUE(part.bytes == whole);
  EXPECT_EQ(protocol::crc32c(part.bytes), part.object_crc);

  // A map name of 5000 characters: NOT_FOUND naming the map, its echo
  // bounded (unbounded it made 15 KB of metadata, which the client refused
  // as RESOURCE_EXHAUSTED).
  fr.set_map(std::string(5000, 'm'));
  fr.set_offset(0);
  Fetched none;
  const grpc::Status long_name = fetch_map(*meas, as(v1::ROLE_VIEWER), fr, none);
  EXPECT_EQ(long_name.error_code(), grpc::StatusCode::NOT_FOUND) << long_name.error_message().substr(0, 200);
  EXPECT_LE(long_name.error_message().size(), protocol::kMaxErrorMessageBytes);
  ASSERT_TRUE(protocol::error_detail(long_name).has_value());
  EXPECT_EQ(protocol::error_detail(long_name)->field(), "map");

  // The stalled stream held nothing up, and the daemon still answers.
  v1::GetStatusResponse st;
  EXPECT_TRUE(tool->GetStatus(as(v1::ROLE_VIEWER).get(), v1::GetStatusRequest(), &st).ok());
  EXPECT_EQ(st.results_since_start(), 2u);
  stalled.TryCancel();
}

TEST_F(ApiOnSimTool, BadRequestsAreRefusedByNameAndChangeNothing) {
  auto recipes = v1::Recipes::NewStub(channel_);
  auto meas = v1::Measurements::NewStub(channel_);
  auto tool = v1::Tool::NewStub(channel_);
  v1::ListRecipesResponse before;
  ASSERT_TRUE(recipes->List(as(v1::ROLE_VIEWER).get(), v1::ListRecipesRequest(), &before).ok());

  struct Refusal {
    const char* what;
    grpc::Status status;
    grpc::StatusCode code;
    std::uint32_t fault;
    std::string field;
  };
  std::vector<Refusal> got;
  // A message above the limit: refused by gRPC before the service sees it.
  {
    v1::PutRecipeRequest big;
    big.set_json(std::string(5u << 20, ' '));
    v1::PutRecipeResponse r;
    const grpc::Status s = recipes->Put(as(v1::ROLE_ENGINEER).get(), big, &r);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  }
  // A recipe with a wrong field, by Put and by Validate.
  {
    v1::GetRecipeRequest get;
    get.set_name("sim-300");
    v1::GetRecipeResponse g;
    ASSERT_TRUE(recipes->Get(as(v1::ROLE_VIEWER).get(), get, &g).ok());
    auto doc = nlohmann::json::parse(g.recipe().json());
    doc["name"] = "wrong";
    doc["fringes"]["steps"] = 2;
    v1::PutRecipeRequest put;
    put.set_json(doc.dump());
    v1::PutRecipeResponse r;
    got.push_back({"recipe field", recipes->Put(as(v1::ROLE_ENGINEER).get(), put, &r), grpc::StatusCode::INVALID_ARGUMENT, 401,
                   "recipe.fringes.steps"});
    v1::ValidateRecipeRequest v;
    v.set_json(doc.dump());
    v1::ValidateRecipeResponse vr;
    ASSERT_TRUE(recipes->Validate(as(v1::ROLE_VIEWER).get(), v, &vr).ok());
    EXPECT_FALSE(vr.valid());
    EXPECT_EQ(vr.error().field(), "recipe.fringes.steps");
    put.set_json("{\"name\": ");
    got.push_back({"not JSON", recipes->Put(as(v1::ROLE_ENGINEER).get(), put, &r), grpc::StatusCode::INVALID_ARGUMENT, 401, ""});
  }
  // Start: an unknown enum, a missing wafer id, a bad slot, no such recipe.
  {
    v1::StartRequest s;
    s.set_wafer_id("sim-300-200");
    s.set_kind(static_cast<v1::MeasurementKind>(99));
    v1::StartResponse r;
    got.push_back({"kind 99", meas->Start(as(v1::ROLE_OPERATOR).get(), s, &r), grpc::StatusCode::INVALID_ARGUMENT, 408, "kind"});
    s.set_kind(v1::MEASUREMENT_KIND_SINGLE);
    s.set_wafer_id("");
    got.push_back({"no wafer id", meas->Start(as(v1::ROLE_OPERATOR).get(), s, &r), grpc::StatusCode::INVALID_ARGUMENT, 403, "wafer_id"});
    s.set_wafer_id("sim-300-200");
    s.set_slot(256);
    got.push_back({"slot 256", meas->Start(as(v1::ROLE_OPERATOR).get(), s, &r), grpc::StatusCode::INVALID_ARGUMENT, 404, "slot"});
    s.set_slot(1);
    s.set_recipe_name("no-such-recipe");
    got.push_back({"no recipe", meas->Start(as(v1::ROLE_OPERATOR).get(), s, &r), grpc::StatusCode::NOT_FOUND, 402, ""});
    // A name of 5000 characters: echoed bounded, so the client reads the
    // NOT_FOUND it was sent, not a RESOURCE_EXHAUSTED of its metadata limit.
    s.set_recipe_name(std::string(5000, 'n'));
    got.push_back({"no recipe of 5000 characters", meas->Start(as(v1::ROLE_OPERATOR).get(), s, &r), grpc::StatusCode::NOT_FOUND, 402,
                   "recipe_name"});
    v1::GetRecipeRequest long_get;
    long_get.set_name(std::string(5000, 'n'));
    v1::GetRecipeResponse long_got;
    got.push_back({"get a recipe of 5000 characters", recipes->Get(as(v1::ROLE_VIEWER).get(), long_get, &long_got),
                   grpc::StatusCode::INVALID_ARGUMENT, 0, "name"});
    s.set_recipe_name("");
    s.set_kind(v1::MEASUREMENT_KIND_POST);
    got.push_back({"post without pre", meas->Start(as(v1::ROLE_OPERATOR).get(), s, &r), grpc::StatusCode::FAILED_PRECONDITION, 303,
                   "wafer_id"});
  }
  // Reads of things that do not exist, and fetch parameters out of range.
  {
    v1::GetMeasurementRequest g;
    g.set_id(12345);
    v1::GetMeasurementResponse r;
    got.push_back({"no measurement", meas->Get(as(v1::ROLE_VIEWER).get(), g, &r), grpc::StatusCode::NOT_FOUND, 407, "id"});
    v1::FetchMapRequest f;
    f.set_id(12345);
    f.set_map("height");
    Fetched x;
    got.push_back({"fetch no measurement", fetch_map(*meas, as(v1::ROLE_VIEWER), f, x), grpc::StatusCode::NOT_FOUND, 407, "id"});
    f.set_chunk_bytes(3u << 20);
    got.push_back({"chunk too big", fetch_map(*meas, as(v1::ROLE_VIEWER), f, x), grpc::StatusCode::INVALID_ARGUMENT, 0, "chunk_bytes"});
    f.set_chunk_bytes(0);
    f.set_encoding(static_cast<v1::MapEncoding>(7));
    got.push_back({"encoding 7", fetch_map(*meas, as(v1::ROLE_VIEWER), f, x), grpc::StatusCode::INVALID_ARGUMENT, 0, "encoding"});
    v1::ListMeasurementsRequest l;
    l.mutable_page()->set_page_size(5000);
    v1::ListMeasurementsResponse lr;
    got.push_back({"page 5000", meas->List(as(v1::ROLE_VIEWER).get(), l, &lr), grpc::StatusCode::INVALID_ARGUMENT, 0, "page.page_size"});
    l.mutable_page()->set_page_size(0);
    l.mutable_page()->set_page_token("garbage");
    got.push_back({"page token", meas->List(as(v1::ROLE_VIEWER).get(), l, &lr), grpc::StatusCode::INVALID_ARGUMENT, 0, "page.page_token"});
    l.mutable_page()->set_page_token("");
    l.mutable_filter()->set_state(static_cast<v1::MeasurementState>(42));
    got.push_back({"state 42", meas->List(as(v1::ROLE_VIEWER).get(), l, &lr), grpc::StatusCode::INVALID_ARGUMENT, 0, "filter.state"});
    v1::WatchEventsRequest we;
    we.add_types(static_cast<v1::EventType>(77));
    auto ctx = as(v1::ROLE_VIEWER);
    auto reader = tool->WatchEvents(ctx.get(), we);
    v1::Event e;
    while (reader->Read(&e)) {
    }
    got.push_back({"event type 77", reader->Finish(), grpc::StatusCode::INVALID_ARGUMENT, 0, "types"});
  }
  for (const Refusal& r : got) {
    SCOPED_TRACE(r.what);
    EXPECT_EQ(r.status.error_code(), r.code) << r.status.error_message();
    auto d = protocol::error_detail(r.status);
    ASSERT_TRUE(d.has_value()) << r.status.error_message();
    EXPECT_EQ(d->code(), r.fault) << protocol::describe(*d);
    if (!r.field.empty()) {
      EXPECT_EQ(d->field(), r.field) << protocol::describe(*d);
    }
    EXPECT_FALSE(d->reason().empty());
    EXPECT_FALSE(r.status.error_message().empty());
    EXPECT_LE(r.status.error_message().size(), protocol::kMaxErrorMessageBytes);
  }
  // Nothing stored changed, and the daemon serves.
  v1::ListRecipesResponse after;
  ASSERT_TRUE(recipes->List(as(v1::ROLE_VIEWER).get(), v1::ListRecipesRequest(), &after).ok());
  EXPECT_EQ(after.SerializeAsString(), before.SerializeAsString());
  v1::ListMeasurementsResponse none;
  ASSERT_TRUE(meas->List(as(v1::ROLE_VIEWER).get(), v1::ListMeasurementsRequest(), &none).ok());
  EXPECT_EQ(none.measurements_size(), 0);
  // The refused changes are in the audit log too, as refused.
  std::istringstream audit(read_file(state() / "audit.log"));
  int audited = 0;
  for (std::string l; std::getline(audit, l); ++audited) {
    const auto line = nlohmann::json::parse(l);
    EXPECT_EQ(line["method"], "Recipes.Put");
    EXPECT_EQ(line["outcome"].get<std::string>().rfind("refused: 401 recipe_invalid", 0), 0u) << line;
  }
  EXPECT_EQ(audited, 2);
  v1::GetStatusResponse st;
  EXPECT_TRUE(tool->GetStatus(as(v1::ROLE_VIEWER).get(), v1::GetStatusRequest(), &st).ok());
  EXPECT_EQ(st.state(), v1::TOOL_STATE_READY);
}

TEST_F(ApiOnSimTool, LoopbackTcpServesTheSameAndReflectionIsOn) {
  TearDown();
  start(FailurePolicy{1000, 0ms, 0ms}, "127.0.0.1:0");
  ASSERT_GT(server_->tcp_port(), 0);
  auto tcp = grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->tcp_port()), grpc::InsecureChannelCredentials());
  auto tool = v1::Tool::NewStub(tcp);
  v1::GetInfoResponse info;
  grpc::ClientContext c;
  deadline(c);
  ASSERT_TRUE(tool->GetInfo(&c, v1::GetInfoRequest(), &info).ok());
  EXPECT_EQ(info.product(), "pmdd");
  EXPECT_TRUE(info.simulated());
  EXPECT_EQ(info.active_calibration_id(), "sim-truth");
  v1::GetStatusResponse st;
  EXPECT_TRUE(tool->GetStatus(as(v1::ROLE_VIEWER).get(), v1::GetStatusRequest(), &st).ok());
  // Reflection: the service grpcurl asks first answers (an empty request
  // is a valid one for its stream).
  const grpc::Status r = raw_call(*tcp, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", "");
  EXPECT_NE(r.error_code(), grpc::StatusCode::UNIMPLEMENTED) << r.error_message();
}

}  // namespace
}  // namespace pmd::api
