// The C++ client's fetch against a server that misbehaves on purpose (the
// Python SDK has the same checks in tests/python/test_offline.py): a
// stream lost mid-way, a chunk whose CRC32C is wrong, an object that
// changes between streams, a fault that never goes away, and an error
// that is not the transport's. A live pmdd cannot be made to do these; a
// fake Measurements service over a Unix socket can. Each case says which
// offsets the client asked for: a resume starts where the checked bytes
// end, never at 0 and never past them.
#include <unistd.h>

#include <cmath>
#include <deque>
#include <filesystem>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include "pmd/client.hpp"
#include "pmd/protocol/crc32c.hpp"
#include "pmd/v1/measurements.grpc.pb.h"
#include "pmd/v1/tool.grpc.pb.h"

namespace {

namespace fs = std::filesystem;
namespace v1 = pmd::v1;

class FakeTool final : public v1::Tool::Service {
  grpc::Status GetInfo(grpc::ServerContext*, const v1::GetInfoRequest*, v1::GetInfoResponse* out) override {
    out->set_product("fake");
    out->set_api_major(1);
    return grpc::Status::OK;
  }
};

enum class Fault { kNone, kBreakAfter, kCorrupt, kOtherObject };

// A 7 x 5 float32 map (140 bytes) served in 24-byte chunks. Each stream
// takes the next fault off the list: kBreakAfter n ends it UNAVAILABLE
// (no detail: a lost connection) after n chunks, kCorrupt n sends chunk n
// with a wrong CRC32C, kOtherObject serves other bytes (another object CRC).
class FakeMeasurements final : public v1::Measurements::Service {
 public:
  FakeMeasurements() {
    std::vector<float> v(35);
    for (std::size_t k = 0; k < v.size(); ++k) v[k] = 0.5f * static_cast<float>(k) - 3.0f;
    v[0] = std::nanf("");
    raw.assign(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float));
  }

  grpc::Status FetchMap(grpc::ServerContext*, const v1::FetchMapRequest* req, grpc::ServerWriter<v1::FetchMapResponse>* w) override {
    std::pair<Fault, int> fault{Fault::kNone, 0};
    {
      std::lock_guard lock(mu_);
      offsets.push_back(req->offset());
      if (!faults.empty()) {
        fault = faults.front();
        faults.pop_front();
      }
    }
    if (req->map() != "height") return grpc::Status(grpc::StatusCode::NOT_FOUND, "no such map");
    const std::string data = fault.first == Fault::kOtherObject ? std::string(raw.rbegin(), raw.rend()) : raw;
    if (req->offset() > data.size()) return grpc::Status(grpc::StatusCode::OUT_OF_RANGE, "beyond the end");
    const std::uint32_t whole = pmd::protocol::crc32c(data);
    std::size_t at = req->offset();
    for (int sent = 0;; ++sent) {
      if (fault.first == Fault::kBreakAfter && fault.second == sent)
        return grpc::Status(grpc::StatusCode::UNAVAILABLE, "simulated: connection lost");
      const std::string piece = data.substr(at, 24);
      v1::FetchMapResponse r;
      v1::Chunk* c = r.mutable_chunk();
      c->set_offset(at);
      c->set_total_size(data.size());
      c->set_data(piece);
      c->set_crc32c(pmd::protocol::crc32c(piece) ^ (fault.first == Fault::kCorrupt && fault.second == sent ? 1u : 0u));
      c->set_object_crc32c(whole);
      c->set_last(at + piece.size() == data.size());
      if (sent == 0) {
        v1::Grid* g = r.mutable_grid();
        g->set_x0_mm(-3);
        g->set_y0_mm(-2);
        g->set_dx_mm(1);
        g->set_dy_mm(1);
        g->set_nx(7);
        g->set_ny(5);
        r.set_unit("um");
      }
      if (!w->Write(r)) return grpc::Status::OK;
      at += piece.size();
      if (at == data.size()) return grpc::Status::OK;
    }
  }

  std::string raw;
  std::deque<std::pair<Fault, int>> faults;
  std::vector<std::uint64_t> offsets;

 private:
  std::mutex mu_;
};

class SdkFaults : public ::testing::Test {
 protected:
  void SetUp() override {
    socket_ = fs::temp_directory_path() / ("pmd_sdk_faults_" + std::to_string(::getpid()) + ".sock");
    fs::remove(socket_);
    grpc::ServerBuilder b;
    b.AddListeningPort("unix:" + socket_.string(), grpc::InsecureServerCredentials());
    b.RegisterService(&tool_);
    b.RegisterService(&measurements_);
    server_ = b.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    pmd::ConnectOptions o;
    o.target = "unix:" + socket_.string();
    o.token = "fake-token-fake-token";
    o.fetch_retries = 3;
    auto c = pmd::Client::connect(o);
    ASSERT_TRUE(c.ok()) << c.error().describe();
    client_ = std::move(*c);
  }
  void TearDown() override {
    client_.reset();
    if (server_) server_->Shutdown();
    fs::remove(socket_);
  }
  pmd::Result<std::string> fetch() { return client_->fetch_map_bytes(1, "height", v1::MAP_ENCODING_RAW_F32LE); }

  fs::path socket_;
  FakeTool tool_;
  FakeMeasurements measurements_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<pmd::Client> client_;
};

TEST_F(SdkFaults, AWholeFetchIsOneStream) {
  auto got = fetch();
  ASSERT_TRUE(got.ok()) << got.error().describe();
  EXPECT_EQ(*got, measurements_.raw);
  EXPECT_EQ(measurements_.offsets, std::vector<std::uint64_t>({0}));
}

TEST_F(SdkFaults, ALostStreamResumesWhereTheCheckedBytesEnd) {
  measurements_.faults = {{Fault::kBreakAfter, 2}};
  auto got = fetch();
  ASSERT_TRUE(got.ok()) << got.error().describe();
  EXPECT_EQ(*got, measurements_.raw);
  EXPECT_EQ(measurements_.offsets, std::vector<std::uint64_t>({0, 48}));
}

TEST_F(SdkFaults, ABadChunkIsDroppedAndFetchedAgain) {
  measurements_.faults = {{Fault::kCorrupt, 3}, {Fault::kCorrupt, 0}};
  auto got = fetch();
  ASSERT_TRUE(got.ok()) << got.error().describe();
  EXPECT_EQ(*got, measurements_.raw);
  // Chunks 0..2 passed; chunk 3 (offset 72) failed twice, then came whole.
  EXPECT_EQ(measurements_.offsets, std::vector<std::uint64_t>({0, 72, 72}));
}

TEST_F(SdkFaults, AnObjectThatChangedBetweenStreamsIsFetchedAgainFromTheStart) {
  measurements_.faults = {{Fault::kBreakAfter, 1}, {Fault::kOtherObject, 0}};
  auto got = fetch();
  ASSERT_TRUE(got.ok()) << got.error().describe();
  EXPECT_EQ(*got, measurements_.raw);  // never a mix of the two objects
  EXPECT_EQ(measurements_.offsets, std::vector<std::uint64_t>({0, 24, 0}));
}

TEST_F(SdkFaults, AFaultThatStaysGivesUpAfterTheRetries) {
  for (int k = 0; k < 10; ++k) measurements_.faults.push_back({Fault::kCorrupt, 0});
  auto got = fetch();
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.error().grpc_code, static_cast<int>(grpc::StatusCode::DATA_LOSS)) << got.error().describe();
  EXPECT_NE(got.error().message.find("failed its CRC32C"), std::string::npos) << got.error().message;
  EXPECT_EQ(measurements_.offsets.size(), 4u);  // the first attempt and fetch_retries = 3 more
}

TEST_F(SdkFaults, AnErrorThatIsNotTheTransportsIsNotRetried) {
  auto got = client_->fetch_map_bytes(1, "no_such_map", v1::MAP_ENCODING_RAW_F32LE);
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.error().grpc_code, static_cast<int>(grpc::StatusCode::NOT_FOUND));
  EXPECT_EQ(measurements_.offsets.size(), 1u);
}

TEST_F(SdkFaults, TheMapValuesComeWithTheirGrid) {
  measurements_.faults = {{Fault::kBreakAfter, 1}};
  auto m = client_->fetch_map(1, "height");
  ASSERT_TRUE(m.ok()) << m.error().describe();
  EXPECT_EQ(m->grid.nx, 7u);
  EXPECT_EQ(m->grid.ny, 5u);
  EXPECT_EQ(m->unit, "um");
  ASSERT_EQ(m->values.size(), 35u);
  EXPECT_TRUE(std::isnan(m->values[0]));
  EXPECT_EQ(m->values[34], 0.5f * 34 - 3.0f);
}

}  // namespace
