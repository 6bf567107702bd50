// The messages of pmd.v1 without a network: every message type survives
// serialization with every field set; every RPC names its least role, and
// SPEC.md's roles table says the same; SPEC.md's fault table covers every
// code of docs/errors.md with the status status_code_for_fault() gives; the
// ErrorDetail rides in a grpc::Status and comes back out.
#include <fstream>
#include <map>
// GCC 12's libstdc++ <regex>, inlined at -O1 under -fsanitize=address
// (the asan preset), trips -Wmaybe-uninitialized inside std::function's
// move (GCC bug 105616): a false positive in the library, not in this
// file. Off for the whole file: the warning is reported where the library
// code is inlined, after the include.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>
#include <google/protobuf/reflection.h>
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include "pmd/protocol/errors.hpp"
#include "pmd/v1/calibration.pb.h"
#include "pmd/v1/common.pb.h"
#include "pmd/v1/config.pb.h"
#include "pmd/v1/errors.pb.h"
#include "pmd/v1/measurements.pb.h"
#include "pmd/v1/recipes.pb.h"
#include "pmd/v1/tool.pb.h"

namespace {

namespace gp = google::protobuf;

// One message of each file, named: this also makes the linker keep every
// file's generated code (it registers the descriptors).
std::vector<const gp::FileDescriptor*> proto_files() {
  return {pmd::v1::Chunk::descriptor()->file(),           pmd::v1::ErrorDetail::descriptor()->file(),
          pmd::v1::GetInfoRequest::descriptor()->file(),  pmd::v1::RecipeVersion::descriptor()->file(),
          pmd::v1::Measurement::descriptor()->file(),     pmd::v1::CalibrationInfo::descriptor()->file(),
          pmd::v1::GetConfigRequest::descriptor()->file()};
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in) << "cannot read " << path;
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void collect(const gp::Descriptor* d, std::vector<const gp::Descriptor*>& out) {
  if (d->options().map_entry()) return;  // part of its map field, not a type of the API
  out.push_back(d);
  for (int i = 0; i < d->nested_type_count(); ++i) collect(d->nested_type(i), out);
}

std::vector<const gp::Descriptor*> all_messages() {
  std::vector<const gp::Descriptor*> out;
  for (const auto* f : proto_files())
    for (int i = 0; i < f->message_type_count(); ++i) collect(f->message_type(i), out);
  return out;
}

// Sets every field to a value that is not its default (the last enum
// value, non-zero numbers, two elements in a repeated field, the first
// member of a oneof), recursively; `salt` varies the values.
void fill(gp::Message& m, int depth, int salt) {
  const gp::Descriptor* d = m.GetDescriptor();
  const gp::Reflection* r = m.GetReflection();
  for (int i = 0; i < d->field_count(); ++i) {
    const gp::FieldDescriptor* f = d->field(i);
    if (f->real_containing_oneof() != nullptr && f->index_in_oneof() != 0) continue;
    const int n = f->is_repeated() ? 2 : 1;
    for (int k = 0; k < n; ++k) {
      const int v = salt + 10 * i + k + 1;
      const bool rep = f->is_repeated();
      switch (f->cpp_type()) {
        case gp::FieldDescriptor::CPPTYPE_INT32:
          rep ? r->AddInt32(&m, f, -v) : r->SetInt32(&m, f, -v);
          break;
        case gp::FieldDescriptor::CPPTYPE_INT64:
          rep ? r->AddInt64(&m, f, -(std::int64_t{v} << 40)) : r->SetInt64(&m, f, -(std::int64_t{v} << 40));
          break;
        case gp::FieldDescriptor::CPPTYPE_UINT32:
          rep ? r->AddUInt32(&m, f, 0xF0000000u + static_cast<std::uint32_t>(v))
              : r->SetUInt32(&m, f, 0xF0000000u + static_cast<std::uint32_t>(v));
          break;
        case gp::FieldDescriptor::CPPTYPE_UINT64:
          rep ? r->AddUInt64(&m, f, (std::uint64_t{1} << 63) + static_cast<std::uint64_t>(v))
              : r->SetUInt64(&m, f, (std::uint64_t{1} << 63) + static_cast<std::uint64_t>(v));
          break;
        case gp::FieldDescriptor::CPPTYPE_DOUBLE:
          rep ? r->AddDouble(&m, f, v + 0.125) : r->SetDouble(&m, f, v + 0.125);
          break;
        case gp::FieldDescriptor::CPPTYPE_FLOAT:
          rep ? r->AddFloat(&m, f, static_cast<float>(v) + 0.5f) : r->SetFloat(&m, f, static_cast<float>(v) + 0.5f);
          break;
        case gp::FieldDescriptor::CPPTYPE_BOOL:
          rep ? r->AddBool(&m, f, true) : r->SetBool(&m, f, true);
          break;
        case gp::FieldDescriptor::CPPTYPE_ENUM: {
          const gp::EnumDescriptor* e = f->enum_type();
          const gp::EnumValueDescriptor* last = e->value(e->value_count() - 1);
          rep ? r->AddEnum(&m, f, last) : r->SetEnum(&m, f, last);
          break;
        }
        case gp::FieldDescriptor::CPPTYPE_STRING: {
          // Bytes fields get every byte value, strings UTF-8 beyond ASCII.
          std::string s = f->type() == gp::FieldDescriptor::TYPE_BYTES ? std::string("\0\x01\xFF", 3) : "wafer \xC2\xB5m ";
          s += std::to_string(v);
          rep ? r->AddString(&m, f, s) : r->SetString(&m, f, s);
          break;
        }
        case gp::FieldDescriptor::CPPTYPE_MESSAGE:
          if (depth < 4) fill(rep ? *r->AddMessage(&m, f) : *r->MutableMessage(&m, f), depth + 1, v);
          break;
      }
    }
  }
}

TEST(Messages, EveryTypeRoundTripsWithEveryFieldSet) {
  const auto messages = all_messages();
  // Not a fixed count (it grows with the API): at least the request and
  // response of every RPC are among them.
  std::set<std::string> names;
  for (const auto* d : messages) names.insert(d->full_name());
  for (const auto* f : proto_files())
    for (int s = 0; s < f->service_count(); ++s)
      for (int m = 0; m < f->service(s)->method_count(); ++m) {
        const auto* method = f->service(s)->method(m);
        EXPECT_TRUE(names.count(method->input_type()->full_name())) << method->full_name();
        EXPECT_TRUE(names.count(method->output_type()->full_name())) << method->full_name();
      }

  for (const gp::Descriptor* d : messages) {
    SCOPED_TRACE(d->full_name());
    const gp::Message* prototype = gp::MessageFactory::generated_factory()->GetPrototype(d);
    ASSERT_NE(prototype, nullptr);
    std::unique_ptr<gp::Message> original(prototype->New());
    fill(*original, 0, 0);
    // Every field is really set (an empty message still must round-trip).
    const gp::Reflection* r = original->GetReflection();
    for (int i = 0; i < d->field_count(); ++i) {
      const auto* f = d->field(i);
      if (f->real_containing_oneof() != nullptr && f->index_in_oneof() != 0) continue;
      if (f->is_repeated()) {
        EXPECT_EQ(r->FieldSize(*original, f), 2) << f->name();
      } else {
        EXPECT_TRUE(r->HasField(*original, f)) << f->name();
      }
    }
    std::string wire;
    ASSERT_TRUE(original->SerializeToString(&wire));
    std::unique_ptr<gp::Message> parsed(prototype->New());
    ASSERT_TRUE(parsed->ParseFromString(wire));
    EXPECT_TRUE(gp::util::MessageDifferencer::Equals(*original, *parsed)) << original->DebugString() << "\nvs\n"
                                                                          << parsed->DebugString();
    // Nothing is lost or added on the way: the copy serializes to as many bytes.
    std::string again;
    ASSERT_TRUE(parsed->SerializeToString(&again));
    EXPECT_EQ(wire.size(), again.size());
  }
}

TEST(Messages, TypedRequestsRoundTrip) {
  // The requests clients build most, by their generated API.
  pmd::v1::StartRequest start;
  start.set_wafer_id("sim-300-200");
  start.set_lot("LOT-42");
  start.set_slot(25);
  start.set_kind(pmd::v1::MEASUREMENT_KIND_POST);
  start.set_recipe_name("oxide-300");
  start.set_recipe_version(3);
  pmd::v1::StartRequest start2;
  ASSERT_TRUE(start2.ParseFromString(start.SerializeAsString()));
  EXPECT_EQ(start2.wafer_id(), "sim-300-200");
  EXPECT_EQ(start2.slot(), 25u);
  EXPECT_EQ(start2.kind(), pmd::v1::MEASUREMENT_KIND_POST);
  ASSERT_TRUE(start2.has_recipe_version());
  EXPECT_EQ(start2.recipe_version(), 3u);
  // Presence: an unset version (the latest) differs from version 0.
  pmd::v1::StartRequest latest;
  latest.set_wafer_id("w");
  pmd::v1::StartRequest latest2;
  ASSERT_TRUE(latest2.ParseFromString(latest.SerializeAsString()));
  EXPECT_FALSE(latest2.has_recipe_version());

  pmd::v1::Measurement m;
  m.set_id(17);
  m.set_state(pmd::v1::MEASUREMENT_STATE_DONE);
  m.set_stress_mean_mpa(0.0);  // measured as exactly zero: present, not absent
  pmd::v1::Measurement m2;
  ASSERT_TRUE(m2.ParseFromString(m.SerializeAsString()));
  EXPECT_TRUE(m2.has_stress_mean_mpa());
  EXPECT_FALSE(m2.has_bow_um());

  pmd::v1::UploadCalibrationRequest up;
  up.mutable_chunk()->set_offset(4096);
  up.mutable_chunk()->set_data("abc");
  pmd::v1::UploadCalibrationRequest up2;
  ASSERT_TRUE(up2.ParseFromString(up.SerializeAsString()));
  EXPECT_EQ(up2.part_case(), pmd::v1::UploadCalibrationRequest::kChunk);
  EXPECT_EQ(up2.chunk().offset(), 4096u);
}

TEST(Messages, UnknownFieldsOfANewerPeerSurviveAnOlderOne) {
  // Additive changes only (SPEC.md "Compatibility"): a field an old
  // client does not know is kept when it passes a message on, and an
  // unknown enum number stays a number (proto3 enums are open).
  pmd::v1::Measurement m;
  m.set_id(5);
  std::string wire = m.SerializeAsString();
  // Field 1000, varint 77: a field from the future.
  wire += std::string("\xC0\x3E\x4D", 3);
  // Field 9 (state) = 99, a value this version does not define.
  wire += std::string("\x48\x63", 2);
  pmd::v1::Measurement parsed;
  ASSERT_TRUE(parsed.ParseFromString(wire));
  EXPECT_EQ(parsed.id(), 5);
  EXPECT_EQ(static_cast<int>(parsed.state()), 99);
  EXPECT_FALSE(pmd::v1::MeasurementState_IsValid(parsed.state())) << "the server refuses it by name, SPEC.md";
  const std::string out = parsed.SerializeAsString();
  EXPECT_NE(out.find(std::string("\xC0\x3E\x4D", 3)), std::string::npos) << "unknown field dropped";
}

// --- Roles: the descriptor's option and SPEC.md's table.

const char* role_word(pmd::v1::Role r) {
  switch (r) {
    case pmd::v1::ROLE_PUBLIC: return "public";
    case pmd::v1::ROLE_VIEWER: return "viewer";
    case pmd::v1::ROLE_OPERATOR: return "operator";
    case pmd::v1::ROLE_ENGINEER: return "engineer";
    case pmd::v1::ROLE_ADMIN: return "admin";
    default: return "unspecified";
  }
}

TEST(Roles, EveryMethodHasItsRoleAndSpecSaysTheSame) {
  // SPEC.md rows: | `Service.Method` | role | ... (capitalised: the
  // capabilities table below it has rows of the same shape, lower case).
  const std::string spec = read_text(PMD_SOURCE_DIR "/protocol/SPEC.md");
  std::map<std::string, std::string> table;
  const std::regex row(R"(^\| `([A-Z]\w*\.[A-Z]\w*)` \| (\w+) \|)");
  std::istringstream lines(spec);
  for (std::string line; std::getline(lines, line);) {
    std::smatch m;
    if (std::regex_search(line, m, row)) {
      EXPECT_TRUE(table.emplace(m[1], m[2]).second) << "twice in SPEC.md: " << m[1];
    }
  }
  std::set<std::string> methods;
  for (const auto* f : proto_files())
    for (int s = 0; s < f->service_count(); ++s)
      for (int i = 0; i < f->service(s)->method_count(); ++i) {
        const auto* method = f->service(s)->method(i);
        const std::string name = f->service(s)->name() + "." + method->name();
        methods.insert(name);
        const pmd::v1::Role role = method->options().GetExtension(pmd::v1::min_role);
        EXPECT_NE(role, pmd::v1::ROLE_UNSPECIFIED) << name << " has no (pmd.v1.min_role) option";
        ASSERT_TRUE(table.count(name)) << name << " is missing from SPEC.md's roles table";
        EXPECT_EQ(table[name], role_word(role)) << name;
      }
  for (const auto& [name, role] : table) EXPECT_TRUE(methods.count(name)) << "SPEC.md lists " << name << ", the .proto files do not";
  // Only GetInfo is public (every call but info is refused without a token).
  for (const auto& [name, role] : table)
    if (role == "public") {
      EXPECT_EQ(name, "Tool.GetInfo");
    }
}

// --- Faults: docs/errors.md, SPEC.md's table, status_code_for_fault().

const std::map<std::string, grpc::StatusCode>& status_names() {
  static const std::map<std::string, grpc::StatusCode> m{
      {"OK", grpc::StatusCode::OK},
      {"CANCELLED", grpc::StatusCode::CANCELLED},
      {"UNKNOWN", grpc::StatusCode::UNKNOWN},
      {"INVALID_ARGUMENT", grpc::StatusCode::INVALID_ARGUMENT},
      {"DEADLINE_EXCEEDED", grpc::StatusCode::DEADLINE_EXCEEDED},
      {"NOT_FOUND", grpc::StatusCode::NOT_FOUND},
      {"ALREADY_EXISTS", grpc::StatusCode::ALREADY_EXISTS},
      {"PERMISSION_DENIED", grpc::StatusCode::PERMISSION_DENIED},
      {"RESOURCE_EXHAUSTED", grpc::StatusCode::RESOURCE_EXHAUSTED},
      {"FAILED_PRECONDITION", grpc::StatusCode::FAILED_PRECONDITION},
      {"ABORTED", grpc::StatusCode::ABORTED},
      {"OUT_OF_RANGE", grpc::StatusCode::OUT_OF_RANGE},
      {"UNIMPLEMENTED", grpc::StatusCode::UNIMPLEMENTED},
      {"INTERNAL", grpc::StatusCode::INTERNAL},
      {"UNAVAILABLE", grpc::StatusCode::UNAVAILABLE},
      {"DATA_LOSS", grpc::StatusCode::DATA_LOSS},
      {"UNAUTHENTICATED", grpc::StatusCode::UNAUTHENTICATED},
  };
  return m;
}

TEST(Faults, SpecTableCoversDocsErrorsAndMatchesTheCode) {
  // docs/errors.md (generated from faults.cpp): | 101 | `door_open` | ...
  std::map<unsigned, std::string> doc;
  {
    const std::regex row(R"(^\| (\d+) \| `([a-z_]+)` \|)");
    std::istringstream lines(read_text(PMD_SOURCE_DIR "/docs/errors.md"));
    for (std::string line; std::getline(lines, line);) {
      std::smatch m;
      if (std::regex_search(line, m, row)) doc[static_cast<unsigned>(std::stoul(m[1]))] = m[2];
    }
  }
  ASSERT_FALSE(doc.empty()) << "no fault rows read from docs/errors.md";
  // SPEC.md: | 101 | `door_open` | `FAILED_PRECONDITION` | why |
  std::map<unsigned, std::pair<std::string, std::string>> spec;
  {
    const std::regex row(R"(^\| (\d+) \| `([a-z_]+)` \| `([A-Z_]+)` \|)");
    std::istringstream lines(read_text(PMD_SOURCE_DIR "/protocol/SPEC.md"));
    for (std::string line; std::getline(lines, line);) {
      std::smatch m;
      if (std::regex_search(line, m, row)) spec[static_cast<unsigned>(std::stoul(m[1]))] = {m[2], m[3]};
    }
  }
  for (const auto& [code, name] : doc) {
    SCOPED_TRACE(std::to_string(code) + " " + name);
    ASSERT_TRUE(spec.count(code)) << "missing from SPEC.md's fault table";
    EXPECT_EQ(spec[code].first, name);
    ASSERT_TRUE(status_names().count(spec[code].second)) << spec[code].second << " is not a gRPC status code";
    EXPECT_EQ(pmd::protocol::status_code_for_fault(code), status_names().at(spec[code].second));
    if (code != 0) {
      EXPECT_NE(pmd::protocol::status_code_for_fault(code), grpc::StatusCode::OK);
    }
  }
  for (const auto& [code, row] : spec) EXPECT_TRUE(doc.count(code)) << "SPEC.md maps " << code << ", docs/errors.md has no such code";
}

TEST(Faults, UnknownCodesFallBackToTheirFamily) {
  // A daemon newer than this library may send codes it does not know.
  using pmd::protocol::status_code_for_fault;
  EXPECT_EQ(status_code_for_fault(199), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(status_code_for_fault(299), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(status_code_for_fault(399), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(status_code_for_fault(499), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(status_code_for_fault(599), grpc::StatusCode::INTERNAL);
  EXPECT_EQ(status_code_for_fault(699), grpc::StatusCode::INTERNAL);
  EXPECT_EQ(status_code_for_fault(99), grpc::StatusCode::UNKNOWN);
  EXPECT_EQ(status_code_for_fault(700), grpc::StatusCode::UNKNOWN);
}

TEST(Faults, ErrorDetailTravelsInTheStatus) {
  pmd::v1::ErrorDetail d;
  d.set_code(401);
  d.set_name("recipe_invalid");
  d.set_field("recipe.fringes.steps");
  d.set_reason("must be 3 .. 64, got 2");
  d.set_action("fix the field the message names");
  const grpc::Status s = pmd::protocol::fault_status(d);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(s.error_message(), "401 recipe_invalid: recipe.fringes.steps: must be 3 .. 64, got 2");
  // The details are a google.rpc.Status: code, message, one Any.
  pmd::v1::RpcStatus rpc;
  ASSERT_TRUE(rpc.ParseFromString(s.error_details()));
  EXPECT_EQ(rpc.code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(rpc.message(), s.error_message());
  ASSERT_EQ(rpc.details_size(), 1);
  EXPECT_EQ(rpc.details(0).type_url(), "type.googleapis.com/pmd.v1.ErrorDetail");
  pmd::v1::ErrorDetail via_any;
  ASSERT_TRUE(rpc.details(0).UnpackTo(&via_any)) << "protobuf's own Any unpacks it";
  const auto back = pmd::protocol::error_detail(s);
  ASSERT_TRUE(back.has_value());
  EXPECT_TRUE(gp::util::MessageDifferencer::Equals(*back, d));
  EXPECT_TRUE(gp::util::MessageDifferencer::Equals(via_any, d));

  // An API-level error: no fault number, the field and reason all the same.
  pmd::v1::ErrorDetail api;
  api.set_field("chunk_bytes");
  api.set_reason("must be at most 2097152");
  const grpc::Status s2 = pmd::protocol::make_status(grpc::StatusCode::INVALID_ARGUMENT, api);
  EXPECT_EQ(s2.error_message(), "chunk_bytes: must be at most 2097152");
  EXPECT_EQ(pmd::protocol::error_detail(s2)->field(), "chunk_bytes");

  // Statuses that carry nothing of ours.
  EXPECT_FALSE(pmd::protocol::error_detail(grpc::Status::OK).has_value());
  EXPECT_FALSE(pmd::protocol::error_detail(grpc::Status(grpc::StatusCode::UNAVAILABLE, "connection refused")).has_value());
  EXPECT_FALSE(pmd::protocol::error_detail(grpc::Status(grpc::StatusCode::INTERNAL, "x", "\xFF\xFF not a message")).has_value());
  // A detail with code 0 never makes an OK status.
  EXPECT_EQ(pmd::protocol::fault_status(api).error_code(), grpc::StatusCode::UNKNOWN);
}

TEST(Faults, WhatAStatusEchoesIsBoundedAndUtf8) {
  using pmd::protocol::bounded_text;
  EXPECT_EQ(bounded_text("map \"height\"", 64), "map \"height\"");
  // Valid UTF-8 stays as it is; a byte that starts no character is U+FFFD
  // (a lone continuation byte, an overlong '/', a surrogate, past U+10FFFF).
  EXPECT_EQ(bounded_text("\xC3\xA9\xE2\x82\xAC\xF0\x9F\x98\x80", 64), "\xC3\xA9\xE2\x82\xAC\xF0\x9F\x98\x80");
  EXPECT_EQ(bounded_text("a\x80" "b", 64), "a\xEF\xBF\xBD" "b");
  EXPECT_EQ(bounded_text("\xC0\xAF", 64), "\xEF\xBF\xBD\xEF\xBF\xBD");
  EXPECT_EQ(bounded_text("\xED\xA0\x80", 64), "\xEF\xBF\xBD\xEF\xBF\xBD\xEF\xBF\xBD");
  EXPECT_EQ(bounded_text("\xF4\x90\x80\x80", 64).substr(0, 3), "\xEF\xBF\xBD");
  EXPECT_EQ(bounded_text("\xE2\x82", 64), "\xEF\xBF\xBD\xEF\xBF\xBD");  // cut short
  // Longer than the bound: cut at a character's start, saying how much.
  const std::string long_name(5000, 'x');
  const std::string cut = bounded_text(long_name, 100);
  EXPECT_LE(cut.size(), 100u);
  EXPECT_NE(cut.find("bytes more)"), std::string::npos) << cut;
  std::string euros;
  for (int i = 0; i < 100; ++i) euros += "\xE2\x82\xAC";
  const std::string e = bounded_text(euros, 64);
  EXPECT_LE(e.size(), 64u);
  EXPECT_EQ(e.find("..."), 3 * (e.find("...") / 3)) << "no character cut in half: " << e;

  // In a status: a 5000-byte field and reason, one not UTF-8, travel within
  // the bounds, and the details still parse.
  pmd::v1::ErrorDetail d;
  d.set_code(402);
  d.set_name("recipe_not_found");
  d.set_field(std::string(5000, 'f'));
  d.set_reason("no recipe \"" + long_name + "\xFF\"");
  const grpc::Status s = pmd::protocol::fault_status(d);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_LE(s.error_message().size(), pmd::protocol::kMaxErrorMessageBytes);
  EXPECT_LE(s.error_details().size(), 4096u);
  const auto back = pmd::protocol::error_detail(s);
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(back->code(), 402u);
  EXPECT_LE(back->field().size(), pmd::protocol::kMaxErrorFieldBytes);
  EXPECT_LE(back->reason().size(), pmd::protocol::kMaxErrorReasonBytes);
  EXPECT_EQ(back->reason().rfind("no recipe \"xxx", 0), 0u);
  // A message given whole is bounded the same way.
  EXPECT_LE(pmd::protocol::make_status(grpc::StatusCode::INTERNAL, d, std::string(9000, 'm')).error_message().size(),
            pmd::protocol::kMaxErrorMessageBytes);
}

}  // namespace
