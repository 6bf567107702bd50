// The version of pmd.v1 these .proto files define, and the daemon's default
// limits (what GetInfo reports in Limits unless the config says otherwise).
// SPEC.md "Compatibility" and "Limits" explain each.
#pragma once

#include <cstdint>

namespace pmd::v1 {
class Limits;
}

namespace pmd::protocol {

// Raised by one with every additive release of the v1 .proto files
// (SPEC.md "Compatibility", which lists what each added); the major is the
// package name's.
inline constexpr std::uint32_t kApiMajor = 1;
inline constexpr std::uint32_t kApiMinor = 1;

// Every message in either direction. 4 MiB is the receive limit every gRPC
// implementation applies by default, so a client in any language talks to
// pmdd without configuring it; the daemon sets it explicitly all the same
// (limits are set, never left to a library's defaults), for sends too.
inline constexpr std::uint32_t kMaxMessageBytes = 4u << 20;
// A chunk's data: half the message limit, so that a chunk and its
// envelope (offset, sizes, CRCs, the grid) always fit in one message.
inline constexpr std::uint32_t kMaxChunkBytes = 2u << 20;
// The default chunk: small enough that a resumed transfer repeats little
// and a 601 x 601 float32 map (1.4 MB) arrives in two messages.
inline constexpr std::uint32_t kDefaultChunkBytes = 1u << 20;
// Listings: a Measurement record is a few hundred bytes, so 1000 stay far
// below the message limit; the store itself queries at most 10000.
inline constexpr std::uint32_t kMaxPageSize = 1000;
inline constexpr std::uint32_t kDefaultPageSize = 100;
// The store's bound on a recipe's JSON text (store.hpp put_recipe: 1 MiB);
// a config is read by the same kind of strict reader, under the same bound.
inline constexpr std::uint32_t kMaxRecipeBytes = 1u << 20;
inline constexpr std::uint32_t kMaxConfigBytes = 1u << 20;
// A calibration file is JSON read under limits::kMaxJsonBytes (64 MiB,
// firmware/metrology/core/limits.hpp).
inline constexpr std::uint64_t kMaxCalibrationBytes = std::uint64_t{64} << 20;
// Start's fields, as the store validates them (store.hpp MeasurementRecord;
// docs/errors.md 403 and 404).
inline constexpr std::uint32_t kMaxWaferIdLength = 32;
inline constexpr std::uint32_t kMaxLotLength = 16;
inline constexpr std::uint32_t kMaxSlot = 255;
// A subscriber's queue on the controller's event bus (events.hpp
// subscribe's default capacity).
inline constexpr std::uint32_t kEventQueueCapacity = 256;

// Fills `limits` with the defaults above.
void default_limits(v1::Limits& limits);

}  // namespace pmd::protocol
