#include "api/request_ids.hpp"

namespace pmd::api {

Status RequestIds::check(const std::string& request_id) const {
  if (request_id.size() > 64) return invalid("request_id", "must be 1 .. 64 printable ASCII characters, got " + std::to_string(request_id.size()));
  for (unsigned char c : request_id)
    if (c < 0x20 || c > 0x7e) return invalid("request_id", "must be printable ASCII");
  return Status::Ok();
}

}  // namespace pmd::api
