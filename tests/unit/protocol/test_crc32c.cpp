// CRC32C against the published vectors (RFC 3720 appendix B.4, and the
// "123456789" check value of the CRC catalogue), and the table-driven
// implementation against the polynomial's bit-by-bit definition.
#include <array>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "pmd/protocol/crc32c.hpp"

namespace {

using pmd::protocol::crc32c;
using pmd::protocol::crc32c_extend;

std::span<const std::byte> bytes(const std::vector<unsigned char>& v) { return std::as_bytes(std::span(v)); }

// The definition, one bit at a time (reflected 0x1EDC6F41, register and
// result inverted): slow, and independent of the tables under test.
std::uint32_t crc32c_bitwise(const std::vector<unsigned char>& data) {
  std::uint32_t reg = 0xFFFFFFFFu;
  for (unsigned char b : data) {
    reg ^= b;
    for (int k = 0; k < 8; ++k) reg = (reg >> 1) ^ ((reg & 1u) ? 0x82F63B78u : 0u);
  }
  return ~reg;
}

TEST(Crc32c, Rfc3720Vectors) {
  // RFC 3720 B.4 "CRC Examples" (the CRC as a number; the RFC lists its
  // bytes as sent, least significant first).
  EXPECT_EQ(crc32c(bytes(std::vector<unsigned char>(32, 0x00))), 0x8A9136AAu) << "32 bytes of zeros";
  EXPECT_EQ(crc32c(bytes(std::vector<unsigned char>(32, 0xFF))), 0x62A8AB43u) << "32 bytes of 0xFF";
  std::vector<unsigned char> up(32), down(32);
  for (int i = 0; i < 32; ++i) {
    up[i] = static_cast<unsigned char>(i);
    down[i] = static_cast<unsigned char>(31 - i);
  }
  EXPECT_EQ(crc32c(bytes(up)), 0x46DD794Eu) << "0 .. 31 ascending";
  EXPECT_EQ(crc32c(bytes(down)), 0x113FDB5Cu) << "31 .. 0 descending";
  // An iSCSI SCSI Read (10) command PDU, 48 bytes.
  const std::vector<unsigned char> pdu{0x01, 0xC0, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
                                       0x00, 0x00, 0x00, 0x00, 0x14, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04, 0x00,
                                       0x00, 0x00, 0x00, 0x14, 0x00, 0x00, 0x00, 0x18, 0x28, 0x00, 0x00, 0x00,
                                       0x00, 0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00};
  EXPECT_EQ(crc32c(bytes(pdu)), 0xD9963A56u) << "iSCSI read command PDU";
}

TEST(Crc32c, CheckValueAndEmpty) {
  // The catalogue's check value: CRC-32C ("CRC-32/ISCSI") of ASCII "123456789".
  EXPECT_EQ(crc32c(std::string_view("123456789")), 0xE3069283u);
  EXPECT_EQ(crc32c(std::string_view()), 0u) << "no data: the inversions cancel";
}

TEST(Crc32c, InstructionAndTablesMatchTheBitwiseDefinition) {
  // Every length through several 8-byte blocks plus a tail, at every start
  // alignment: the slicing loop and the byte loop both, and their seam.
  std::mt19937 rng(20261217);
  std::vector<unsigned char> buffer(300 + 8);
  for (auto& b : buffer) b = static_cast<unsigned char>(rng());
  for (std::size_t start = 0; start < 8; ++start)
    for (std::size_t n = 0; n <= 300; ++n) {
      const std::vector<unsigned char> data(buffer.begin() + static_cast<std::ptrdiff_t>(start),
                                            buffer.begin() + static_cast<std::ptrdiff_t>(start + n));
      // crc32c() takes SSE 4.2's instruction where the CPU has it; the
      // tables are what any other CPU runs: both against the definition.
      ASSERT_EQ(crc32c(bytes(data)), crc32c_bitwise(data)) << "start " << start << ", length " << n;
      const std::string_view text(reinterpret_cast<const char*>(data.data()), data.size());
      ASSERT_EQ(pmd::protocol::crc32c_extend_portable(0, text), crc32c_bitwise(data)) << "tables, start " << start << ", length " << n;
    }
}

TEST(Crc32c, ExtendEqualsOneRunAtEverySplit) {
  // What a client resuming a transfer does: CRC the part it has, then
  // extend over what follows.
  std::mt19937 rng(7);
  std::vector<unsigned char> data(1000);
  for (auto& b : data) b = static_cast<unsigned char>(rng());
  const std::uint32_t whole = crc32c(bytes(data));
  for (std::size_t split = 0; split <= data.size(); ++split) {
    const auto all = bytes(data);
    ASSERT_EQ(crc32c_extend(crc32c(all.first(split)), all.subspan(split)), whole) << "split at " << split;
  }
  EXPECT_EQ(crc32c_extend(0, bytes(data)), whole);
}

TEST(Crc32c, DetectsEverySingleBitFlip) {
  std::vector<unsigned char> data(64);
  for (std::size_t i = 0; i < data.size(); ++i) data[i] = static_cast<unsigned char>(i * 37);
  const std::uint32_t good = crc32c(bytes(data));
  for (std::size_t bit = 0; bit < data.size() * 8; ++bit) {
    data[bit / 8] ^= static_cast<unsigned char>(1u << (bit % 8));
    ASSERT_NE(crc32c(bytes(data)), good) << "bit " << bit;
    data[bit / 8] ^= static_cast<unsigned char>(1u << (bit % 8));
  }
}

}  // namespace
