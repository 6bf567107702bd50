// CRC32C (Castagnoli, the iSCSI CRC of RFC 3720 section 12.1): the check
// of every chunk and of every whole object that crosses the API
// (pmd.v1.Chunk). Castagnoli rather than zlib's CRC-32 because it detects
// more error patterns at these lengths and is what gRPC's peers already use
// for the same job (Google Cloud Storage, iSCSI, ext4), so a client in any
// language finds a library for it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

namespace pmd::protocol {

// CRC32C of `data`.
std::uint32_t crc32c(std::span<const std::byte> data);
std::uint32_t crc32c(std::string_view data);

// Continues a CRC over more data: crc32c_extend(crc32c(a), b) == crc32c(a + b),
// and crc32c_extend(0, b) == crc32c(b). For an object received in chunks
// (and resumed mid-way), checked against Chunk.object_crc32c at the end.
std::uint32_t crc32c_extend(std::uint32_t crc, std::span<const std::byte> data);
std::uint32_t crc32c_extend(std::uint32_t crc, std::string_view data);

// The same by tables alone, whatever the CPU (the hardware path is checked
// against it).
std::uint32_t crc32c_extend_portable(std::uint32_t crc, std::string_view data);

}  // namespace pmd::protocol
