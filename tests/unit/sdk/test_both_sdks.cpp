// Both SDKs in one process, as an application that links the C++ client
// and loads a plug-in built on the C API does: the C library is built on
// the C++ one and both share libpmd_protocol, so pmd.v1's descriptors are
// registered once (with a copy in each library, protobuf aborted the
// process as it loaded). A measurement started through one is seen, with
// the same values, through the other.
#include <gtest/gtest.h>

#include <cmath>

#include "live_pmdd.hpp"
#include "pmd/client.hpp"
#include "pmd/pmd.h"

namespace {

using pmd::test::LivePmdd;

bool answers(const std::string& target) {
  pmd::ConnectOptions o;
  o.target = target;
  o.connect_timeout = std::chrono::milliseconds(500);
  return pmd::Client::connect(o).ok();
}

TEST(SdkBoth, TheCAndTheCppClientWorkSideBySideInOneProcess) {
  LivePmdd pmdd(answers);
  ASSERT_TRUE(pmdd.ready()) << pmdd.log();
  pmd::ConnectOptions o;
  o.target = pmdd.target();
  o.role = "operator";
  auto cpp = pmd::Client::connect(o);
  ASSERT_TRUE(cpp.ok()) << cpp.error().describe();
  pmd_client* c = nullptr;
  ASSERT_EQ(pmd_connect(pmdd.target().c_str(), nullptr, nullptr, "operator", &c), PMD_OK) << pmd_last_error_message();

  // Started through C, waited for through C++.
  int64_t id = 0;
  ASSERT_EQ(pmd_start(c, "sim-300-80", "", 0, PMD_KIND_SINGLE, "", &id), PMD_OK) << pmd_last_error_message();
  auto done = (*cpp)->wait(id, std::chrono::minutes(5));
  ASSERT_TRUE(done.ok()) << done.error().describe();
  EXPECT_EQ(done->state(), pmd::v1::MEASUREMENT_STATE_DONE) << done->error_message();
  pmd_measurement m;
  ASSERT_EQ(pmd_get_measurement(c, id, &m), PMD_OK) << pmd_last_error_message();
  EXPECT_EQ(m.bow_um, done->bow_um());
  pmd_tool_status st;
  ASSERT_EQ(pmd_get_status(c, &st), PMD_OK);
  auto cs = (*cpp)->status();
  ASSERT_TRUE(cs.ok());
  EXPECT_EQ(st.last_result_id, static_cast<int64_t>(cs->last_result_id()));
  EXPECT_EQ(st.last_result_id, id);
  pmd_close(c);
}

}  // namespace
