#include "dataset/paths.hpp"

#include <filesystem>

namespace pmd {

Status check_inside_directory(const std::string& file, const std::string& field, const std::string& directory) {
  if (file.empty()) return invalid(field, "must not be empty");
  // A NUL would cut the name short in the C APIs that open it.
  if (file.find('\0') != std::string::npos) return invalid(field, "must not contain a NUL character");
  const std::filesystem::path p(file);
  if (p.is_absolute() || p.has_root_name() || p.has_root_directory())
    return invalid(field, "\"" + file + "\" is absolute; it must be a path inside the " + directory + " directory");
  // Walk the components: the depth below the directory must never go
  // negative (lexically_normal would hide a "a/../../x" that climbs out).
  int depth = 0;
  for (const auto& part : p) {
    if (part == "..") {
      if (--depth < 0)
        return invalid(field, "\"" + file + "\" climbs out with \"..\"; it must be a path inside the " + directory +
                                  " directory");
    } else if (!part.empty() && part != ".") {
      ++depth;
    }
  }
  if (depth == 0) return invalid(field, "\"" + file + "\" names the " + directory + " directory itself, not a file");
  return Status::Ok();
}

}  // namespace pmd
