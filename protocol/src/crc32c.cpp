#include "pmd/protocol/crc32c.hpp"

#include <array>
#include <cstring>

namespace pmd::protocol {
namespace {

// The Castagnoli polynomial 0x1EDC6F41, bit-reflected (the CRC is computed
// least significant bit first, as RFC 3720 specifies).
constexpr std::uint32_t kPolyReflected = 0x82F63B78u;

// Slicing-by-8 tables: table[0] is the classic byte-at-a-time table;
// table[k][b] is the CRC of byte b followed by k zero bytes, so eight
// input bytes fold in with eight look-ups and no loop-carried shift per
// byte. Chunk CRCs sit on the bulk frame path (they must keep up with
// 300 MB/s),
// where one byte per step would cost a core.
using Tables = std::array<std::array<std::uint32_t, 256>, 8>;

constexpr Tables make_tables() {
  Tables t{};
  for (std::uint32_t b = 0; b < 256; ++b) {
    std::uint32_t c = b;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? (c >> 1) ^ kPolyReflected : c >> 1;
    t[0][b] = c;
  }
  for (std::size_t k = 1; k < 8; ++k)
    for (std::size_t b = 0; b < 256; ++b) t[k][b] = (t[k - 1][b] >> 8) ^ t[0][t[k - 1][b] & 0xFFu];
  return t;
}

constexpr Tables kTables = make_tables();

// The register runs inverted (initial value and final xor 0xFFFFFFFF), so
// leading zero bytes change the CRC.
std::uint32_t update(std::uint32_t reg, const unsigned char* p, std::size_t n) {
  while (n >= 8) {
    // Assembled byte by byte: no alignment or byte-order assumption.
    const std::uint32_t lo = reg ^ (std::uint32_t{p[0]} | std::uint32_t{p[1]} << 8 | std::uint32_t{p[2]} << 16 |
                                    std::uint32_t{p[3]} << 24);
    reg = kTables[7][lo & 0xFFu] ^ kTables[6][(lo >> 8) & 0xFFu] ^ kTables[5][(lo >> 16) & 0xFFu] ^
          kTables[4][lo >> 24] ^ kTables[3][p[4]] ^ kTables[2][p[5]] ^ kTables[1][p[6]] ^ kTables[0][p[7]];
    p += 8;
    n -= 8;
  }
  while (n-- > 0) reg = (reg >> 8) ^ kTables[0][(reg ^ *p++) & 0xFFu];
  return reg;
}

#if defined(__x86_64__) && defined(__GNUC__)
// SSE 4.2's crc32 instruction computes this very CRC (Castagnoli), eight
// bytes an instruction: about ten times the tables' rate on the map and
// frame transfers. Chosen at run time: the baseline x86-64 build must run
// on a CPU without it.
__attribute__((target("sse4.2"))) std::uint32_t update_sse42(std::uint32_t reg, const unsigned char* p, std::size_t n) {
  std::uint64_t r = reg;
  while (n >= 8) {
    std::uint64_t v;
    std::memcpy(&v, p, 8);  // x86 is little-endian: the bytes in stream order
    r = __builtin_ia32_crc32di(r, v);
    p += 8;
    n -= 8;
  }
  auto r32 = static_cast<std::uint32_t>(r);
  while (n-- > 0) r32 = __builtin_ia32_crc32qi(r32, *p++);
  return r32;
}

bool have_sse42() {
  static const bool yes = __builtin_cpu_supports("sse4.2");
  return yes;
}

std::uint32_t update_best(std::uint32_t reg, const unsigned char* p, std::size_t n) {
  return have_sse42() ? update_sse42(reg, p, n) : update(reg, p, n);
}
#else
std::uint32_t update_best(std::uint32_t reg, const unsigned char* p, std::size_t n) { return update(reg, p, n); }
#endif

}  // namespace

std::uint32_t crc32c_extend(std::uint32_t crc, std::span<const std::byte> data) {
  return ~update_best(~crc, reinterpret_cast<const unsigned char*>(data.data()), data.size());
}

std::uint32_t crc32c_extend(std::uint32_t crc, std::string_view data) {
  return ~update_best(~crc, reinterpret_cast<const unsigned char*>(data.data()), data.size());
}

std::uint32_t crc32c_extend_portable(std::uint32_t crc, std::string_view data) {
  return ~update(~crc, reinterpret_cast<const unsigned char*>(data.data()), data.size());
}

std::uint32_t crc32c(std::span<const std::byte> data) { return crc32c_extend(0, data); }
std::uint32_t crc32c(std::string_view data) { return crc32c_extend(0, data); }

}  // namespace pmd::protocol
