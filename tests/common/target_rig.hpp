// The target rig (tests/target/README.md) from a test binary's side: whether
// it runs in the rig, and the screendump handshake with the host.
// Header-only, no dependency but the standard library.
#pragma once

#include <cctype>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

namespace pmd::target {

// True inside the rig's guest (run.sh sets PMD_TARGET=1).
inline bool in_rig() {
  const char* v = std::getenv("PMD_TARGET");
  return v != nullptr && std::string(v) == "1";
}

// An environment variable of the rig ("" when unset).
inline std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr ? std::string(v) : std::string();
}

// What qemu showed on the display: width x height RGB triplets, row by row.
struct Screendump {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;
  std::string error;  // empty on success; otherwise what failed and why

  bool ok() const { return error.empty(); }
  // Pixel (x, y) as 0xRRGGBB.
  std::uint32_t at(int x, int y) const {
    const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                           static_cast<std::size_t>(x)) * 3;
    return static_cast<std::uint32_t>(rgb[i]) << 16 | static_cast<std::uint32_t>(rgb[i + 1]) << 8 |
           rgb[i + 2];
  }
};

// Parses a binary PPM (P6, maxval 255) as qemu's screendump writes it.
inline Screendump parse_ppm(const std::string& bytes, const std::string& name) {
  Screendump d;
  std::size_t pos = 0;
  auto token = [&]() -> std::string {
    for (;;) {
      while (pos < bytes.size() && std::isspace(static_cast<unsigned char>(bytes[pos]))) ++pos;
      if (pos < bytes.size() && bytes[pos] == '#') {
        while (pos < bytes.size() && bytes[pos] != '\n') ++pos;
        continue;
      }
      break;
    }
    const std::size_t start = pos;
    while (pos < bytes.size() && !std::isspace(static_cast<unsigned char>(bytes[pos]))) ++pos;
    return bytes.substr(start, pos - start);
  };
  const std::string magic = token(), w = token(), h = token(), maxval = token();
  if (magic != "P6" || maxval != "255" || w.empty() || h.empty() ||
      w.find_first_not_of("0123456789") != std::string::npos ||
      h.find_first_not_of("0123456789") != std::string::npos || pos >= bytes.size()) {
    d.error = name + ": not a P6 PPM with maxval 255";
    return d;
  }
  d.width = std::stoi(w);
  d.height = std::stoi(h);
  ++pos;  // the one whitespace byte after maxval
  const std::size_t want = static_cast<std::size_t>(d.width) * static_cast<std::size_t>(d.height) * 3;
  if (bytes.size() - pos != want) {
    d.error = name + ": " + std::to_string(bytes.size() - pos) + " bytes of pixels, " +
              std::to_string(d.width) + "x" + std::to_string(d.height) + " needs " +
              std::to_string(want);
    return d;
  }
  d.rgb.assign(bytes.begin() + static_cast<std::ptrdiff_t>(pos), bytes.end());
  return d;
}

// Asks the host for qemu's screendump of the display and waits for it: the
// handshake of tests/target/README.md ("Screendump handshake").
inline Screendump screendump(std::chrono::milliseconds timeout = std::chrono::seconds(30)) {
  namespace fs = std::filesystem;
  Screendump d;
  const std::string share = env("PMD_TARGET_SHARE");
  if (share.empty()) {
    d.error = "screendump: PMD_TARGET_SHARE is not set (not in the target rig)";
    return d;
  }
  const fs::path request = fs::path(share) / "screendump.request";
  const fs::path done = fs::path(share) / "screendump.done";
  const fs::path ppm = fs::path(share) / "screendump.ppm";
  std::error_code ec;
  fs::remove(done, ec);
  {
    std::ofstream r(request);
    if (!r) {
      d.error = "screendump: cannot create " + request.string();
      return d;
    }
  }
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!fs::exists(done, ec)) {
    if (std::chrono::steady_clock::now() > deadline) {
      fs::remove(request, ec);
      d.error = "screendump: no " + done.string() + " after " + std::to_string(timeout.count()) +
                " ms (is the host side of run.sh alive?)";
      return d;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  auto slurp = [](const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  };
  const std::string host_error = slurp(done);
  if (host_error.empty()) {
    d = parse_ppm(slurp(ppm), ppm.string());
  } else {
    d.error = "screendump: " + host_error.substr(0, host_error.find('\n'));
  }
  // The request goes first: with .done gone first, the host would serve it again.
  fs::remove(request, ec);
  fs::remove(done, ec);
  return d;
}

}  // namespace pmd::target
