#include "base/version.hpp"

namespace pmd {

std::string version_line(std::string_view program) {
  std::string s(program);
  s += ' ';
  s += version();
  s += " (revision ";
  s += build_revision();
  s += ')';
  return s;
}

}  // namespace pmd
