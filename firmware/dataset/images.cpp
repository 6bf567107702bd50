#include "dataset/images.hpp"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>

#include "dataset/codecs.hpp"
#include "dataset/files.hpp"
#include "json/json_fields.hpp"
#include "dataset/result.hpp"
#include "metrology/core/limits.hpp"

namespace pmd {

namespace fs = std::filesystem;

namespace {

// The whole file, refused above limits::kMaxImageFileBytes before reading.
Expected<std::vector<unsigned char>> read_bytes(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return Error{ErrorCode::kNotFound, path.string(), "no such file"};
  const std::uintmax_t size = fs::file_size(path, ec);
  if (ec) return Error{ErrorCode::kIo, path.string(), "cannot read: " + ec.message()};
  if (size > limits::kMaxImageFileBytes)
    return Error{ErrorCode::kFormat, path.string(),
                 std::to_string(size) + " bytes is above the limit of " + std::to_string(limits::kMaxImageFileBytes) +
                     " bytes for an image file"};
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{ErrorCode::kIo, path.string(), "cannot open"};
  std::vector<unsigned char> bytes(static_cast<std::size_t>(size));
  in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (static_cast<std::uintmax_t>(in.gcount()) != size) return Error{ErrorCode::kIo, path.string(), "short read"};
  return bytes;
}

Status check_size(const ImageSize& got, const std::optional<ImageSize>& expected, const std::string& expected_name,
                  const std::string& name) {
  if (const std::string why = limits::image_size_problem(got.width, got.height); !why.empty())
    return Error{ErrorCode::kFormat, name, why};
  if (expected && got != *expected)
    return Error{ErrorCode::kFormat, name,
                 "is " + std::to_string(got.width) + "x" + std::to_string(got.height) + ", " + expected_name + " is " +
                     std::to_string(expected->width) + "x" + std::to_string(expected->height)};
  return Status::Ok();
}

// A compressed image is no smaller than its samples over the format's
// largest compression ratio, so a short file that declares a large image
// is refused before its buffer is allocated and filled (fuzz_png: a
// 33-byte PNG declaring 8965 x 26884 px, 482 MB; fuzz_tiff: 154 bytes
// declaring 14850 x 16451 float32, 977 MB). Deflate's ratio is at most
// 1032:1 (PNG; TIFF Deflate), LZW's at most 4096 bytes a 9-bit code.
Status check_plausible_size(std::size_t file_bytes, std::uint64_t sample_bytes, std::uint64_t max_ratio, const std::string& name) {
  if (sample_bytes / max_ratio > file_bytes)
    return Error{ErrorCode::kFormat, name,
                 std::to_string(file_bytes) + " bytes cannot hold the " + std::to_string(sample_bytes) +
                     " bytes of samples its header declares (truncated, or a decompression bomb)"};
  return Status::Ok();
}

std::uint32_t be32(const unsigned char* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | std::uint32_t{p[3]};
}

// Little- or big-endian unsigned reads from a TIFF, bounds-checked by the caller.
struct TiffReader {
  std::span<const unsigned char> b;
  bool little = true;
  std::uint64_t get(std::size_t at, int n) const {
    std::uint64_t v = 0;
    for (int k = 0; k < n; ++k) {
      const std::uint64_t byte = b[at + static_cast<std::size_t>(little ? k : n - 1 - k)];
      v |= byte << (8 * k);
    }
    return v;
  }
};

}  // namespace

Status write_frame_png(const fs::path& path, ImageView<std::uint16_t> img, int bit_depth) {
  // Compression level 1: frames are noisy, higher levels cost much time
  // and save little.
  PMD_TRY_ASSIGN(const std::vector<unsigned char> bytes, codec::encode_gray_png(img, bit_depth, 1, path.string()));
  return write_file_atomic(path, bytes);
}

Status write_frame_png(const fs::path& path, const Image<std::uint16_t>& img, int bit_depth) {
  if (img.width <= 0 || img.height <= 0 ||
      img.data.size() != static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height))
    return Error{ErrorCode::kInvalidArgument, path.string(), "empty image, or not width x height samples"};
  return write_frame_png(path, view(img), bit_depth);
}

Expected<ImageSize> png_header_size(std::span<const unsigned char> b, const std::string& name) {
  static constexpr unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  // Signature, then the IHDR chunk: length 13, "IHDR", width, height (big
  // endian), bit depth, colour type.
  if (b.size() < 33 || !std::equal(std::begin(kSignature), std::end(kSignature), b.begin()))
    return Error{ErrorCode::kFormat, name, "not a PNG file"};
  if (be32(&b[8]) != 13 || std::memcmp(&b[12], "IHDR", 4) != 0)
    return Error{ErrorCode::kFormat, name, "PNG does not start with an IHDR chunk"};
  const std::uint32_t w = be32(&b[16]), h = be32(&b[20]);
  const unsigned depth = b[24], colour = b[25];
  if (w > static_cast<std::uint32_t>(limits::kMaxImageSidePx) || h > static_cast<std::uint32_t>(limits::kMaxImageSidePx) ||
      w == 0 || h == 0)
    return Error{ErrorCode::kFormat, name, limits::image_size_problem(w, h)};
  if (colour != 0) return Error{ErrorCode::kFormat, name, "frame must be single-channel grayscale"};
  if (depth != 8 && depth != 16) return Error{ErrorCode::kFormat, name, "frame must be 8- or 16-bit"};
  const ImageSize size{static_cast<int>(w), static_cast<int>(h)};
  PMD_TRY(check_size(size, std::nullopt, "", name));
  return size;
}

Expected<ImageSize> tiff_header_size(std::span<const unsigned char> b, const std::string& name) {
  const Error not_tiff{ErrorCode::kFormat, name, "not a TIFF file"};
  if (b.size() < 8) return not_tiff;
  TiffReader r{b, b[0] == 'I'};
  if (!((b[0] == 'I' && b[1] == 'I') || (b[0] == 'M' && b[1] == 'M'))) return not_tiff;
  const std::uint64_t magic = r.get(2, 2);
  if (magic != 42 && magic != 43) return not_tiff;
  const bool big = magic == 43;  // BigTIFF: 8-byte offsets and counts
  if (big && (b.size() < 16 || r.get(4, 2) != 8)) return not_tiff;
  const std::uint64_t ifd = big ? r.get(8, 8) : r.get(4, 4);
  const std::size_t count_bytes = big ? 8 : 2, entry_bytes = big ? 20 : 12, value_at = big ? 12 : 8;
  if (ifd > b.size() || b.size() - ifd < count_bytes)
    return Error{ErrorCode::kFormat, name, "TIFF directory lies outside the file"};
  const std::uint64_t entries = r.get(static_cast<std::size_t>(ifd), static_cast<int>(count_bytes));
  if (entries > (b.size() - ifd - count_bytes) / entry_bytes)
    return Error{ErrorCode::kFormat, name, "TIFF directory runs past the end of the file"};
  // The tags that size the decoder's buffers. Each must appear at most once
  // as a single SHORT or LONG (LONG8 in BigTIFF): libtiff keeps the first of
  // repeated tags, so a file repeating ImageWidth showed us one size and
  // the decoder another (fuzz_tiff: 514 px here, 65539 px to the decoder, a
  // 2.5 GB allocation).
  struct Sized {
    std::uint64_t tag, value, seen;
  };
  Sized fields[] = {{256, 0, 0}, {257, 0, 0}, {258, 1, 0}, {277, 1, 0}, {339, 1, 0}, {322, 0, 0}, {323, 0, 0}};
  for (std::uint64_t e = 0; e < entries; ++e) {
    const std::size_t at = static_cast<std::size_t>(ifd + count_bytes + e * entry_bytes);
    const std::uint64_t tag = r.get(at, 2), type = r.get(at + 2, 2), count = r.get(at + 4, big ? 8 : 4);
    Sized* f = nullptr;
    for (Sized& c : fields)
      if (c.tag == tag) f = &c;
    if (!f) continue;
    const int n = type == 3 ? 2 : type == 4 ? 4 : type == 16 && big ? 8 : 0;
    if (n == 0 || count != 1 || ++f->seen > 1)
      return Error{ErrorCode::kFormat, name,
                   "TIFF tag " + std::to_string(tag) + " must appear once, as one SHORT or LONG value"};
    f->value = r.get(at + value_at, n);
  }
  const std::uint64_t width = fields[0].value, height = fields[1].value;
  if (width == 0 || height == 0) return Error{ErrorCode::kFormat, name, "TIFF has no ImageWidth / ImageLength"};
  if (width > static_cast<std::uint64_t>(limits::kMaxImageSidePx) || height > static_cast<std::uint64_t>(limits::kMaxImageSidePx))
    return Error{ErrorCode::kFormat, name,
                 limits::image_size_problem(static_cast<std::int64_t>(std::min<std::uint64_t>(width, INT64_MAX / 4)),
                                            static_cast<std::int64_t>(std::min<std::uint64_t>(height, INT64_MAX / 4)))};
  // Tiles (TileWidth 322, TileLength 323; multiples of 16) no larger than
  // the image: the decoder allocates one tile, up to 1 GiB, from them.
  const auto round16 = [](std::uint64_t v) { return (v + 15) / 16 * 16; };
  if (fields[5].value > round16(width) || fields[6].value > round16(height))
    return Error{ErrorCode::kFormat, name, "TIFF tiles are larger than the image"};
  // One 32-bit IEEE float sample a pixel (BitsPerSample 258, SamplesPerPixel
  // 277, SampleFormat 339 = 3): what our maps are, and what bounds the
  // decoder's buffer at 4 bytes a pixel.
  if (fields[2].value != 32 || fields[3].value != 1 || fields[4].value != 3)
    return Error{ErrorCode::kFormat, name, "must be a single-channel float32 TIFF"};
  const ImageSize size{static_cast<int>(width), static_cast<int>(height)};
  PMD_TRY(check_size(size, std::nullopt, "", name));
  return size;
}

Expected<Image<std::uint16_t>> decode_frame_png(std::span<const unsigned char> bytes, const std::string& name,
                                                std::optional<ImageSize> expected, const std::string& expected_name) {
  return catch_bad_alloc(name, [&]() -> Expected<Image<std::uint16_t>> {
    PMD_TRY_ASSIGN(const ImageSize header, png_header_size(bytes, name));
    PMD_TRY(check_size(header, expected, expected_name, name));
    // Each row is a filter byte and the samples, at least a byte each.
    PMD_TRY(check_plausible_size(bytes.size(),
                                 static_cast<std::uint64_t>(header.height) * (1 + static_cast<std::uint64_t>(header.width)), 1032, name));
    return codec::decode_gray_png(bytes, header.width, header.height, name);
  });
}

Expected<Image<std::uint16_t>> read_frame_png(const fs::path& path, std::optional<ImageSize> expected,
                                              const std::string& expected_name) {
  return catch_bad_alloc(path, [&]() -> Expected<Image<std::uint16_t>> {
    PMD_TRY_ASSIGN(const std::vector<unsigned char> bytes, read_bytes(path));
    return decode_frame_png(bytes, path.string(), expected, expected_name);
  });
}

Status write_tiff(const fs::path& path, const Image<float>& img) {
  PMD_TRY_ASSIGN(const std::vector<unsigned char> bytes, codec::encode_float_tiff(img, path.string()));
  return write_file_atomic(path, bytes);
}

Expected<Image<float>> decode_tiff(std::span<const unsigned char> bytes, const std::string& name,
                                   std::optional<ImageSize> expected, const std::string& expected_name) {
  return catch_bad_alloc(name, [&]() -> Expected<Image<float>> {
    PMD_TRY_ASSIGN(const ImageSize header, tiff_header_size(bytes, name));
    PMD_TRY(check_size(header, expected, expected_name, name));
    PMD_TRY(check_plausible_size(bytes.size(), static_cast<std::uint64_t>(header.width) * static_cast<std::uint64_t>(header.height) * 4,
                                 4096 * 8 / 9, name));
    return codec::decode_float_tiff(bytes, header.width, header.height, name);
  });
}

Expected<Image<float>> read_tiff(const fs::path& path, std::optional<ImageSize> expected,
                                 const std::string& expected_name) {
  return catch_bad_alloc(path, [&]() -> Expected<Image<float>> {
    PMD_TRY_ASSIGN(const std::vector<unsigned char> bytes, read_bytes(path));
    return decode_tiff(bytes, path.string(), expected, expected_name);
  });
}

Status write_map_tiff(const fs::path& path, const Map& map) {
  Image<float> img(map.grid.nx, map.grid.ny);
  for (std::size_t i = 0; i < map.v.size(); ++i) img.data[i] = static_cast<float>(map.v[i]);
  return write_tiff(path, img);
}

Expected<Map> read_map_tiff(const fs::path& path, const Grid& grid) {
  // The TIFF's header is compared with the grid before decoding.
  PMD_TRY_ASSIGN(Image<float> img, read_tiff(path, ImageSize{grid.nx, grid.ny}, "the grid"));
  Map m(grid);
  for (std::size_t i = 0; i < m.v.size(); ++i) m.v[i] = img.data[i];
  return m;
}

Status write_map_with_sidecar(const fs::path& path, const Map& map, const std::string& unit) {
  PMD_TRY(write_map_tiff(path, map));
  nlohmann::json side{{"format", "pmd-map/1"}, {"grid", grid_to_json(map.grid)}, {"unit", unit}};
  return write_text_atomic(path.string() + ".json", side.dump(2) + "\n");
}

Expected<Map> read_map_with_sidecar(const fs::path& path) {
  const fs::path side = path.string() + ".json";
  PMD_TRY_ASSIGN(const nlohmann::json j, jf::read_json_file(side));
  PMD_TRY_ASSIGN(const nlohmann::json* g, jf::member(j, "grid", side.string()));
  PMD_TRY_ASSIGN(Grid grid, grid_from_json(*g, side.string() + ":grid"));
  return read_map_tiff(path, grid);
}

}  // namespace pmd
