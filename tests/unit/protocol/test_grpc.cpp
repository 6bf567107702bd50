// A real gRPC server and client over a Unix socket, in process: Tool.GetInfo
// answered by a trivial implementation, and Measurements.FetchMap served
// from a byte object as SPEC.md "Chunked transfers" says, interrupted by
// the client mid-stream and resumed from the offset it had verified.
// The services are test implementations (pmdd's own come with its server);
// the channel, the transport, the stubs and the status details are real.
#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include <grpc/grpc.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include "pmd/protocol/api.hpp"
#include "pmd/protocol/crc32c.hpp"
#include "pmd/protocol/errors.hpp"
#include "pmd/v1/measurements.grpc.pb.h"
#include "pmd/v1/recipes.grpc.pb.h"
#include "pmd/v1/tool.grpc.pb.h"

namespace {

using namespace std::chrono_literals;
using pmd::protocol::crc32c;

class TestTool final : public pmd::v1::Tool::Service {
  grpc::Status GetInfo(grpc::ServerContext*, const pmd::v1::GetInfoRequest*, pmd::v1::GetInfoResponse* out) override {
    out->set_product("pmdd");
    out->set_daemon_version("test");
    out->set_api_major(pmd::protocol::kApiMajor);
    out->set_api_minor(pmd::protocol::kApiMinor);
    out->add_capabilities("measurements.fetch_map");
    out->set_simulated(true);
    (*out->mutable_backends())["camera"] = "sim";
    pmd::protocol::default_limits(*out->mutable_limits());
    return grpc::Status::OK;
  }
};

// Measurement 1 with two maps of pseudo-random bytes (so that a misplaced
// chunk cannot go unseen): "height", 601 x 601 float32 (the benchmark's
// size), and "big", larger than two of the largest chunks.
class TestMeasurements final : public pmd::v1::Measurements::Service {
 public:
  TestMeasurements()
      : height_(random_bytes(std::size_t{601} * 601 * 4, 11)),
        big_(random_bytes(2 * std::size_t{pmd::protocol::kMaxChunkBytes} + 12345, 12)) {}
  const std::string& height() const { return height_; }
  const std::string& big() const { return big_; }

  grpc::Status FetchMap(grpc::ServerContext* context, const pmd::v1::FetchMapRequest* request,
                        grpc::ServerWriter<pmd::v1::FetchMapResponse>* writer) override {
    pmd::v1::ErrorDetail bad;
    if (request->id() != 1) {
      bad.set_code(407);
      bad.set_name("measurement_not_found");
      bad.set_field("id");
      bad.set_reason("no stored measurement " + std::to_string(request->id()));
      return pmd::protocol::fault_status(bad);
    }
    const bool is_height = request->map() == "height";
    if (!is_height && request->map() != "big") {
      bad.set_field("map");
      bad.set_reason("measurement 1 has no map \"" + request->map() + "\"");
      return pmd::protocol::make_status(grpc::StatusCode::NOT_FOUND, bad);
    }
    const std::uint32_t chunk = request->chunk_bytes() == 0 ? pmd::protocol::kDefaultChunkBytes : request->chunk_bytes();
    if (chunk > pmd::protocol::kMaxChunkBytes) {
      bad.set_field("chunk_bytes");
      bad.set_reason("must be at most " + std::to_string(pmd::protocol::kMaxChunkBytes));
      return pmd::protocol::make_status(grpc::StatusCode::INVALID_ARGUMENT, bad);
    }
    const std::string& object = is_height ? height_ : big_;
    const std::uint32_t object_crc = crc32c(object);
    const std::uint64_t total = object.size();
    if (request->offset() > total) {
      bad.set_field("offset");
      bad.set_reason(std::to_string(request->offset()) + " is beyond the map's " + std::to_string(total) + " bytes");
      return pmd::protocol::make_status(grpc::StatusCode::OUT_OF_RANGE, bad);
    }
    std::uint64_t at = request->offset();
    bool first = true;
    do {
      if (context->IsCancelled()) return grpc::Status::CANCELLED;
      const std::uint64_t n = std::min<std::uint64_t>(chunk, total - at);
      pmd::v1::FetchMapResponse response;
      auto* c = response.mutable_chunk();
      c->set_offset(at);
      c->set_total_size(total);
      c->set_data(object.substr(at, n));
      c->set_crc32c(crc32c(c->data()));
      c->set_object_crc32c(object_crc);
      c->set_last(at + n == total);
      if (first && is_height) {
        auto* g = response.mutable_grid();
        g->set_x0_mm(-150);
        g->set_y0_mm(-150);
        g->set_dx_mm(0.5);
        g->set_dy_mm(0.5);
        g->set_nx(601);
        g->set_ny(601);
        response.set_unit("um");
      }
      first = false;
      if (!writer->Write(response)) return grpc::Status::CANCELLED;  // the client went away
      at += n;
    } while (at < total);
    return grpc::Status::OK;
  }

 private:
  static std::string random_bytes(std::size_t n, unsigned seed) {
    std::string s(n, '\0');
    std::mt19937 rng(seed);
    for (auto& ch : s) ch = static_cast<char>(rng());
    return s;
  }
  std::string height_, big_;
};

// Recipes.Put, to see the message limit at work: it accepts whatever
// reaches it.
class TestRecipes final : public pmd::v1::Recipes::Service {
  grpc::Status Put(grpc::ServerContext*, const pmd::v1::PutRecipeRequest* request,
                   pmd::v1::PutRecipeResponse* out) override {
    out->set_name("received " + std::to_string(request->json().size()) + " bytes");
    out->set_version(1);
    out->set_created(true);
    return grpc::Status::OK;
  }
};

class GrpcUnixSocket : public ::testing::Test {
 protected:
  // gRPC 1.51 tears its library down when the last object using it goes
  // (here ~Server), and that joins its executor thread, which may be in an
  // epoll_wait of up to 10 s: seen as a TearDown of 10 s in some runs, the
  // main thread in grpc_shutdown -> grpc_iomgr_shutdown ->
  // Executor::ShutdownAll -> pthread_join (gdb). One reference held for
  // the process's life, never released, keeps that teardown out of the tests.
  static void SetUpTestSuite() {
    static const bool held = (grpc_init(), true);
    (void)held;
  }

  void SetUp() override {
    // A fresh directory per test: the socket path must be short (108 bytes
    // for sun_path), so under /tmp rather than the build tree.
    char tmpl[] = "/tmp/pmd-protocol-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    socket_ = (dir_ / "pmdd.sock").string();
    grpc::ServerBuilder builder;
    builder.AddListeningPort("unix:" + socket_, grpc::InsecureServerCredentials());
    builder.SetMaxReceiveMessageSize(static_cast<int>(pmd::protocol::kMaxMessageBytes));
    builder.SetMaxSendMessageSize(static_cast<int>(pmd::protocol::kMaxMessageBytes));
    builder.RegisterService(&tool_);
    builder.RegisterService(&measurements_);
    builder.RegisterService(&recipes_);
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr) << "no server on " << socket_;
    ASSERT_TRUE(std::filesystem::is_socket(socket_)) << socket_;
    channel_ = grpc::CreateChannel("unix:" + socket_, grpc::InsecureChannelCredentials());
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::system_clock::now() + 5s);
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  // Every call has a deadline, as SPEC.md asks of clients: a broken server
  // fails the test instead of hanging it.
  static void deadline(grpc::ClientContext& c, std::chrono::milliseconds d = 10s) {
    c.set_deadline(std::chrono::system_clock::now() + d);
  }

  std::filesystem::path dir_;
  std::string socket_;
  TestTool tool_;
  TestMeasurements measurements_;
  TestRecipes recipes_;
  std::unique_ptr<grpc::Server> server_;
  std::shared_ptr<grpc::Channel> channel_;
};

TEST_F(GrpcUnixSocket, GetInfoOverARealChannel) {
  auto stub = pmd::v1::Tool::NewStub(channel_);
  grpc::ClientContext context;
  deadline(context);
  pmd::v1::GetInfoResponse info;
  const grpc::Status s = stub->GetInfo(&context, pmd::v1::GetInfoRequest(), &info);
  ASSERT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
  EXPECT_EQ(info.product(), "pmdd");
  EXPECT_EQ(info.api_major(), 1u);
  EXPECT_EQ(info.api_minor(), pmd::protocol::kApiMinor);
  ASSERT_EQ(info.capabilities_size(), 1);
  EXPECT_EQ(info.capabilities(0), "measurements.fetch_map");
  EXPECT_EQ(info.backends().at("camera"), "sim");
  EXPECT_EQ(info.limits().max_message_bytes(), pmd::protocol::kMaxMessageBytes);
  EXPECT_EQ(info.limits().max_chunk_bytes(), pmd::protocol::kMaxChunkBytes);
  EXPECT_EQ(info.limits().max_wafer_id_length(), 32u);
}

// Reads a FetchMap stream into `got` (which may already hold a prefix),
// checking every chunk as SPEC.md says a client must; stops after
// `max_chunks` chunks by cancelling the call. Returns the call's status.
struct Received {
  std::string bytes;
  std::uint32_t crc = 0;  // CRC32C of `bytes`, extended chunk by chunk
  std::uint32_t object_crc = 0;
  std::uint64_t total = 0;
  bool last_seen = false;
  int chunks = 0;
  int grids = 0;
};

grpc::Status fetch(pmd::v1::Measurements::Stub& stub, const pmd::v1::FetchMapRequest& request, Received& got,
                   int max_chunks) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 20s);
  auto reader = stub.FetchMap(&context, request);
  pmd::v1::FetchMapResponse r;
  int n = 0;
  while (reader->Read(&r)) {
    const auto& c = r.chunk();
    if (r.has_grid()) {
      ++got.grids;
      EXPECT_EQ(n, 0) << "the grid comes in a stream's first response";
      EXPECT_EQ(r.grid().nx() * r.grid().ny() * 4u, c.total_size());
    }
    EXPECT_EQ(c.offset(), got.bytes.size()) << "a chunk must start where the last one ended";
    EXPECT_EQ(crc32c(c.data()), c.crc32c()) << "chunk at " << c.offset();
    EXPECT_LE(c.data().size(), request.chunk_bytes() == 0 ? pmd::protocol::kDefaultChunkBytes : request.chunk_bytes());
    EXPECT_EQ(c.last(), c.offset() + c.data().size() == c.total_size());
    got.total = c.total_size();
    got.object_crc = c.object_crc32c();
    got.bytes += c.data();
    got.crc = pmd::protocol::crc32c_extend(got.crc, c.data());
    got.last_seen = got.last_seen || c.last();
    ++got.chunks;
    if (++n == max_chunks) {
      // The interruption: as a lost connection looks to the client.
      context.TryCancel();
      break;
    }
  }
  while (reader->Read(&r)) {
  }  // drain what was in flight; a cancelled call delivers nothing more that counts
  return reader->Finish();
}

TEST_F(GrpcUnixSocket, FetchMapInterruptedThenResumedFromItsOffset) {
  auto stub = pmd::v1::Measurements::NewStub(channel_);
  const std::uint32_t chunk = 64 * 1024;
  pmd::v1::FetchMapRequest request;
  request.set_id(1);
  request.set_map("height");
  request.set_chunk_bytes(chunk);

  Received got;
  const grpc::Status first = fetch(*stub, request, got, 3);
  EXPECT_EQ(first.error_code(), grpc::StatusCode::CANCELLED);
  ASSERT_EQ(got.chunks, 3);
  ASSERT_EQ(got.bytes.size(), 3u * chunk);
  EXPECT_FALSE(got.last_seen);

  // Resume from what was received and checked.
  request.set_offset(got.bytes.size());
  const grpc::Status second = fetch(*stub, request, got, -1);
  ASSERT_TRUE(second.ok()) << second.error_code() << " " << second.error_message();
  EXPECT_TRUE(got.last_seen);
  EXPECT_EQ(got.grids, 2) << "each stream's first response carries the grid";
  ASSERT_EQ(got.total, measurements_.height().size());
  EXPECT_EQ(got.bytes.size(), got.total);
  EXPECT_EQ(got.crc, got.object_crc) << "the reassembled object's CRC32C";
  EXPECT_EQ(got.object_crc, crc32c(measurements_.height()));
  EXPECT_TRUE(got.bytes == measurements_.height()) << "bit for bit";
  // The chunk count follows from the sizes: ceil(total / chunk) in all.
  EXPECT_EQ(static_cast<std::uint64_t>(got.chunks), (got.total + chunk - 1) / chunk);
}

TEST_F(GrpcUnixSocket, FetchMapAtTheEndGivesOneEmptyLastChunk) {
  auto stub = pmd::v1::Measurements::NewStub(channel_);
  pmd::v1::FetchMapRequest request;
  request.set_id(1);
  request.set_map("height");
  request.set_offset(measurements_.height().size());
  Received got;
  got.bytes = measurements_.height();  // the client holds everything already
  got.crc = crc32c(measurements_.height());
  const grpc::Status s = fetch(*stub, request, got, -1);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(got.chunks, 1);
  EXPECT_TRUE(got.last_seen);
  EXPECT_EQ(got.crc, got.object_crc);
}

TEST_F(GrpcUnixSocket, BadFetchesAreRefusedByNameInTheStatusDetails) {
  auto stub = pmd::v1::Measurements::NewStub(channel_);
  struct Case {
    std::int64_t id;
    std::string map;
    std::uint64_t offset;
    std::uint32_t chunk;
    grpc::StatusCode status;
    std::uint32_t code;
    std::string field;
  };
  const std::vector<Case> cases{
      {2, "height", 0, 0, grpc::StatusCode::NOT_FOUND, 407, "id"},
      {1, "no_such_map", 0, 0, grpc::StatusCode::NOT_FOUND, 0, "map"},
      {1, "height", measurements_.height().size() + 1, 0, grpc::StatusCode::OUT_OF_RANGE, 0, "offset"},
      {1, "height", 0, pmd::protocol::kMaxChunkBytes + 1, grpc::StatusCode::INVALID_ARGUMENT, 0, "chunk_bytes"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.field);
    pmd::v1::FetchMapRequest request;
    request.set_id(c.id);
    request.set_map(c.map);
    request.set_offset(c.offset);
    request.set_chunk_bytes(c.chunk);
    Received got;
    const grpc::Status s = fetch(*stub, request, got, -1);
    EXPECT_EQ(s.error_code(), c.status) << s.error_message();
    EXPECT_EQ(got.chunks, 0);
    // Through the real transport: grpc-status-details-bin, parsed back.
    const auto detail = pmd::protocol::error_detail(s);
    ASSERT_TRUE(detail.has_value()) << "no ErrorDetail in the status of " << s.error_message();
    EXPECT_EQ(detail->code(), c.code);
    EXPECT_EQ(detail->field(), c.field);
    EXPECT_FALSE(detail->reason().empty());
  }
}

TEST_F(GrpcUnixSocket, AnUnimplementedMethodIsUnimplementedNotAHang) {
  // A daemon that lacks a method (an older minor) answers UNIMPLEMENTED;
  // clients learn what exists from GetInfo's capabilities instead.
  auto stub = pmd::v1::Tool::NewStub(channel_);
  grpc::ClientContext context;
  deadline(context);
  pmd::v1::GetStatusResponse status;
  const grpc::Status s = stub->GetStatus(&context, pmd::v1::GetStatusRequest(), &status);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNIMPLEMENTED);
}

}  // namespace

namespace {

TEST_F(GrpcUnixSocket, TheLargestChunkFitsAClientsDefaultLimit) {
  // SPEC.md "Limits": a chunk of max_chunk_bytes with its envelope fits in
  // one message under the 4 MiB every gRPC client accepts by default (this
  // channel sets no limit of its own).
  auto stub = pmd::v1::Measurements::NewStub(channel_);
  pmd::v1::FetchMapRequest request;
  request.set_id(1);
  request.set_map("big");
  request.set_chunk_bytes(pmd::protocol::kMaxChunkBytes);
  Received got;
  const grpc::Status s = fetch(*stub, request, got, -1);
  ASSERT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
  EXPECT_EQ(got.chunks, 3);
  EXPECT_TRUE(got.bytes == measurements_.big());
  EXPECT_EQ(got.crc, got.object_crc);
}

TEST_F(GrpcUnixSocket, AMessageAboveTheLimitIsRefusedBeforeTheServiceSeesIt) {
  auto stub = pmd::v1::Recipes::NewStub(channel_);
  for (const std::size_t size : {std::size_t{1000}, std::size_t{pmd::protocol::kMaxMessageBytes} + 1}) {
    SCOPED_TRACE(size);
    grpc::ClientContext context;
    deadline(context);
    pmd::v1::PutRecipeRequest request;
    request.set_json(std::string(size, ' '));
    pmd::v1::PutRecipeResponse response;
    const grpc::Status s = stub->Put(&context, request, &response);
    if (size < pmd::protocol::kMaxMessageBytes) {
      ASSERT_TRUE(s.ok()) << s.error_message();
      EXPECT_EQ(response.name(), "received 1000 bytes");
    } else {
      EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
      EXPECT_FALSE(pmd::protocol::error_detail(s).has_value()) << "gRPC's own refusal carries no detail";
    }
  }
  // The server serves on after it.
  grpc::ClientContext context;
  deadline(context);
  pmd::v1::PutRecipeResponse response;
  EXPECT_TRUE(stub->Put(&context, pmd::v1::PutRecipeRequest(), &response).ok());
}

}  // namespace
