#include "dataset/codecs.hpp"

#include <png.h>
#include <tiffio.h>
#include <zlib.h>  // Z_HUFFMAN_ONLY: libpng compresses through zlib

#include <algorithm>
#include <bit>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <limits>

namespace pmd::codec {

namespace {

constexpr bool kLittleEndianHost = std::endian::native == std::endian::little;

// ---------------------------------------------------------------------------
// PNG. libpng reports an error by longjmp to the setjmp of the call, so
// every libpng call of a read or a write happens in one function that holds
// no C++ object (png_read_into, png_write_from): a longjmp skips no
// destructor. The callbacks never throw into libpng's C frames.

struct PngIo {
  std::span<const unsigned char> in;
  std::size_t at = 0;
  std::vector<unsigned char>* out = nullptr;
  char message[200] = "";
};

void png_fail(png_structp p, png_const_charp msg) {
  auto* io = static_cast<PngIo*>(png_get_error_ptr(p));
  std::snprintf(io->message, sizeof io->message, "%s", msg);
  png_longjmp(p, 1);
}

void png_warn(png_structp, png_const_charp) {}  // a bad ancillary chunk does not stop a frame

void png_read_mem(png_structp p, png_bytep dst, png_size_t n) {
  auto* io = static_cast<PngIo*>(png_get_io_ptr(p));
  if (n > io->in.size() - io->at) png_error(p, "the file ends early");
  std::memcpy(dst, io->in.data() + io->at, n);
  io->at += n;
}

void png_write_mem(png_structp p, png_bytep src, png_size_t n) {
  auto* io = static_cast<PngIo*>(png_get_io_ptr(p));
  bool ok = true;
  try {
    io->out->insert(io->out->end(), src, src + n);
  } catch (const std::bad_alloc&) {
    ok = false;
  }
  if (!ok) png_error(p, "out of memory");
}

void png_flush_mem(png_structp) {}

bool png_read_into(PngIo& io, png_uint_32 width, png_uint_32 height, png_bytep* rows, int* depth_out) {
  png_structp p = png_create_read_struct(PNG_LIBPNG_VER_STRING, &io, png_fail, png_warn);
  if (!p) {
    std::snprintf(io.message, sizeof io.message, "cannot start libpng");
    return false;
  }
  png_infop info = png_create_info_struct(p);
  if (!info) {
    png_destroy_read_struct(&p, nullptr, nullptr);
    std::snprintf(io.message, sizeof io.message, "cannot start libpng");
    return false;
  }
  if (setjmp(png_jmpbuf(p))) {
    png_destroy_read_struct(&p, &info, nullptr);
    return false;
  }
  png_set_read_fn(p, &io, png_read_mem);
  // Nothing larger than the header check allowed, whatever a chunk says.
  png_set_user_limits(p, width, height);
  png_read_info(p, info);
  png_uint_32 w = 0, h = 0;
  int depth = 0, colour = 0, interlace = 0;
  png_get_IHDR(p, info, &w, &h, &depth, &colour, &interlace, nullptr, nullptr);
  if (w != width || h != height) png_error(p, "its size differs from its header's");
  if (colour != PNG_COLOR_TYPE_GRAY || (depth != 8 && depth != 16))
    png_error(p, "frame must be 8- or 16-bit single-channel grayscale");
  if (depth == 16 && kLittleEndianHost) png_set_swap(p);  // PNG samples are big-endian
  (void)png_set_interlace_handling(p);
  png_read_update_info(p, info);
  if (png_get_rowbytes(p, info) != static_cast<png_size_t>(width) * static_cast<png_size_t>(depth / 8))
    png_error(p, "unexpected row size");
  png_read_image(p, rows);
  png_read_end(p, nullptr);
  png_destroy_read_struct(&p, &info, nullptr);
  *depth_out = depth;
  return true;
}

bool png_write_from(PngIo& io, png_uint_32 width, png_uint_32 height, int depth, int level, png_bytep* rows) {
  png_structp p = png_create_write_struct(PNG_LIBPNG_VER_STRING, &io, png_fail, png_warn);
  if (!p) {
    std::snprintf(io.message, sizeof io.message, "cannot start libpng");
    return false;
  }
  png_infop info = png_create_info_struct(p);
  if (!info) {
    png_destroy_write_struct(&p, nullptr);
    std::snprintf(io.message, sizeof io.message, "cannot start libpng");
    return false;
  }
  if (setjmp(png_jmpbuf(p))) {
    png_destroy_write_struct(&p, &info);
    return false;
  }
  png_set_write_fn(p, &io, png_write_mem, png_flush_mem);
  png_set_IHDR(p, info, width, height, depth, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_set_compression_level(p, level);
  // Every row filtered "up" (minus the row above) and Deflate's Huffman
  // coding without string matching: a frame is noise over smooth fringes,
  // where matches are rare and libpng's per-row choice among five filters
  // costs a pass each. Measured on 16-bit rendered frames (docs/performance.md
  // "Raw frames"): 2.2x faster than level 1's defaults, as small or smaller,
  // read as fast. Every PNG reader reads it.
  png_set_compression_strategy(p, Z_HUFFMAN_ONLY);
  png_set_filter(p, PNG_FILTER_TYPE_BASE, PNG_FILTER_UP);
  png_write_info(p, info);
  if (depth == 16 && kLittleEndianHost) png_set_swap(p);
  png_write_image(p, rows);
  png_write_end(p, nullptr);
  png_destroy_write_struct(&p, &info);
  return true;
}

// ---------------------------------------------------------------------------
// TIFF, through libtiff's client I/O over memory. Errors come back through
// the per-file handler (libtiff 4.5's TIFFOpenOptions), never to stderr.

struct TiffMem {
  std::span<const unsigned char> in;       // reading
  std::vector<unsigned char>* out = nullptr;  // writing
  std::uint64_t pos = 0;
  bool out_of_memory = false;
  std::string error;
  std::uint64_t size() const { return out ? out->size() : in.size(); }
};

tmsize_t tiff_read(thandle_t h, void* buf, tmsize_t n) {
  auto* m = static_cast<TiffMem*>(h);
  if (n < 0 || m->out) return 0;
  const std::uint64_t size = m->in.size();
  const std::uint64_t k = m->pos >= size ? 0 : std::min<std::uint64_t>(static_cast<std::uint64_t>(n), size - m->pos);
  if (k > 0) std::memcpy(buf, m->in.data() + m->pos, k);
  m->pos += k;
  return static_cast<tmsize_t>(k);
}

tmsize_t tiff_write(thandle_t h, void* buf, tmsize_t n) {
  auto* m = static_cast<TiffMem*>(h);
  if (n < 0 || !m->out) return 0;
  const auto k = static_cast<std::uint64_t>(n);
  try {
    if (m->pos + k > m->out->size()) m->out->resize(m->pos + k);
  } catch (const std::bad_alloc&) {
    m->out_of_memory = true;
    return 0;
  }
  std::memcpy(m->out->data() + m->pos, buf, k);
  m->pos += k;
  return n;
}

toff_t tiff_seek(thandle_t h, toff_t off, int whence) {
  auto* m = static_cast<TiffMem*>(h);
  const std::uint64_t base = whence == SEEK_CUR ? m->pos : whence == SEEK_END ? m->size() : 0;
  if (off > std::numeric_limits<std::uint64_t>::max() - base) return static_cast<toff_t>(-1);
  m->pos = base + off;
  return m->pos;
}

int tiff_close(thandle_t) { return 0; }
toff_t tiff_size(thandle_t h) { return static_cast<TiffMem*>(h)->size(); }
int tiff_map(thandle_t, void**, toff_t*) { return 0; }
void tiff_unmap(thandle_t, void*, toff_t) {}

int tiff_on_error(TIFF*, void* user, const char* module, const char* fmt, va_list ap) {
  auto* m = static_cast<TiffMem*>(user);
  if (m->error.empty()) {
    char text[200];
    std::vsnprintf(text, sizeof text, fmt, ap);
    try {
      m->error = (module && *module ? std::string(module) + ": " : std::string()) + text;
    } catch (const std::bad_alloc&) {
      m->out_of_memory = true;
    }
  }
  return 1;  // handled: nothing on stderr
}

int tiff_on_warning(TIFF*, void*, const char*, const char*, va_list) { return 1; }

// The largest single buffer libtiff may allocate for a file: a strip or a
// tile of a map at the largest image side, with room.
constexpr tmsize_t kTiffMaxAlloc = tmsize_t{256} << 20;

struct TiffHandle {
  TIFF* t = nullptr;
  TiffHandle(const TiffHandle&) = delete;
  TiffHandle& operator=(const TiffHandle&) = delete;
  TiffHandle(const std::string& name, const char* mode, TiffMem& m) {
    TIFFOpenOptions* opts = TIFFOpenOptionsAlloc();
    if (!opts) return;
    TIFFOpenOptionsSetErrorHandlerExtR(opts, tiff_on_error, &m);
    TIFFOpenOptionsSetWarningHandlerExtR(opts, tiff_on_warning, &m);
    TIFFOpenOptionsSetMaxSingleMemAlloc(opts, kTiffMaxAlloc);
    t = TIFFClientOpenExt(name.c_str(), mode, &m, tiff_read, tiff_write, tiff_seek, tiff_close, tiff_size, tiff_map,
                          tiff_unmap, opts);
    TIFFOpenOptionsFree(opts);
  }
  ~TiffHandle() {
    if (t) TIFFClose(t);
  }
};

Error tiff_error(const std::string& name, const std::string& what, const TiffMem& m) {
  if (m.out_of_memory) return Error{ErrorCode::kInternal, name, "out of memory"};
  return Error{ErrorCode::kFormat, name, what + (m.error.empty() ? "" : ": " + m.error)};
}

}  // namespace

Expected<Image<std::uint16_t>> decode_gray_png(std::span<const unsigned char> bytes, int width, int height,
                                               const std::string& name) {
  if (width <= 0 || height <= 0) return Error{ErrorCode::kFormat, name, "empty image"};
  Image<std::uint16_t> out(width, height);
  std::vector<png_bytep> rows(static_cast<std::size_t>(height));
  for (int y = 0; y < height; ++y) rows[static_cast<std::size_t>(y)] = reinterpret_cast<png_bytep>(&out(0, y));
  PngIo io;
  io.in = bytes;
  int depth = 0;
  if (!png_read_into(io, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), rows.data(), &depth))
    return Error{ErrorCode::kFormat, name, std::string("not a readable PNG: ") + io.message};
  if (depth == 8) {
    // Widened in place, from the end of each row: sample x (byte x) is read
    // before bytes 2x and 2x + 1 are written.
    for (int y = 0; y < height; ++y) {
      std::uint16_t* row = &out(0, y);
      const auto* b = reinterpret_cast<const unsigned char*>(row);
      for (int x = width - 1; x >= 0; --x) row[x] = b[x];
    }
  }
  return out;
}

Expected<std::vector<unsigned char>> encode_gray_png(ImageView<std::uint16_t> img, int bit_depth, int level,
                                                     const std::string& name) {
  if (img.empty() || img.stride < static_cast<std::size_t>(img.width)) return Error{ErrorCode::kInvalidArgument, name, "empty image"};
  const int depth = bit_depth <= 8 ? 8 : 16;
  const auto w = static_cast<std::size_t>(img.width);
  std::vector<unsigned char> narrow;
  std::vector<png_bytep> rows(static_cast<std::size_t>(img.height));
  if (depth == 8) {
    narrow.resize(w * static_cast<std::size_t>(img.height));
    for (int y = 0; y < img.height; ++y) {
      const std::uint16_t* src = img.row(y);
      unsigned char* dst = narrow.data() + static_cast<std::size_t>(y) * w;
      for (std::size_t x = 0; x < w; ++x) {
        if (src[x] > 255)
          return Error{ErrorCode::kInvalidArgument, name,
                       "count " + std::to_string(src[x]) + " does not fit an 8-bit frame (bit depth " + std::to_string(bit_depth) + ")"};
        dst[x] = static_cast<unsigned char>(src[x]);
      }
      rows[static_cast<std::size_t>(y)] = dst;
    }
  } else {
    // libpng only reads the rows (png_write_image takes them non-const).
    for (int y = 0; y < img.height; ++y) rows[static_cast<std::size_t>(y)] = reinterpret_cast<png_bytep>(const_cast<std::uint16_t*>(img.row(y)));
  }
  std::vector<unsigned char> out;
  out.reserve(w * static_cast<std::size_t>(img.height));
  PngIo io;
  io.out = &out;
  if (!png_write_from(io, static_cast<png_uint_32>(img.width), static_cast<png_uint_32>(img.height), depth, level, rows.data())) {
    if (std::strcmp(io.message, "out of memory") == 0) return Error{ErrorCode::kInternal, name, "out of memory"};
    return Error{ErrorCode::kIo, name, std::string("cannot encode PNG: ") + io.message};
  }
  return out;
}

Expected<Image<float>> decode_float_tiff(std::span<const unsigned char> bytes, int width, int height, const std::string& name) {
  if (width <= 0 || height <= 0) return Error{ErrorCode::kFormat, name, "empty image"};
  TiffMem m;
  m.in = bytes;
  TiffHandle h(name, "rm", m);  // "m": no memory mapping (it is memory already)
  if (!h.t) return tiff_error(name, "not a readable TIFF", m);
  std::uint32_t w = 0, ht = 0;
  std::uint16_t bits = 0, samples = 0, format = 0;
  if (!TIFFGetField(h.t, TIFFTAG_IMAGEWIDTH, &w) || !TIFFGetField(h.t, TIFFTAG_IMAGELENGTH, &ht))
    return tiff_error(name, "TIFF has no ImageWidth / ImageLength", m);
  TIFFGetFieldDefaulted(h.t, TIFFTAG_BITSPERSAMPLE, &bits);
  TIFFGetFieldDefaulted(h.t, TIFFTAG_SAMPLESPERPIXEL, &samples);
  TIFFGetFieldDefaulted(h.t, TIFFTAG_SAMPLEFORMAT, &format);
  if (w != static_cast<std::uint32_t>(width) || ht != static_cast<std::uint32_t>(height))
    return Error{ErrorCode::kFormat, name,
                 "decodes to " + std::to_string(w) + "x" + std::to_string(ht) + " but its header says " + std::to_string(width) +
                     "x" + std::to_string(height)};
  if (bits != 32 || samples != 1 || format != SAMPLEFORMAT_IEEEFP)
    return Error{ErrorCode::kFormat, name, "must be a single-channel float32 TIFF"};
  Image<float> out(width, height);
  if (TIFFIsTiled(h.t)) {
    std::uint32_t tw = 0, th = 0;
    if (!TIFFGetField(h.t, TIFFTAG_TILEWIDTH, &tw) || !TIFFGetField(h.t, TIFFTAG_TILELENGTH, &th) || tw == 0 || th == 0)
      return tiff_error(name, "TIFF tiles without a size", m);
    const tmsize_t tile_bytes = TIFFTileSize(h.t);
    if (tile_bytes != static_cast<tmsize_t>(tw) * static_cast<tmsize_t>(th) * 4)
      return tiff_error(name, "unexpected TIFF tile size", m);
    std::vector<float> tile(static_cast<std::size_t>(tw) * static_cast<std::size_t>(th));
    for (std::uint32_t y0 = 0; y0 < ht; y0 += th)
      for (std::uint32_t x0 = 0; x0 < w; x0 += tw) {
        if (TIFFReadTile(h.t, tile.data(), x0, y0, 0, 0) < 0) return tiff_error(name, "cannot decode a TIFF tile", m);
        const std::uint32_t nx = std::min(tw, w - x0), ny = std::min(th, ht - y0);
        for (std::uint32_t y = 0; y < ny; ++y)
          std::copy_n(tile.data() + static_cast<std::size_t>(y) * tw, nx, &out(static_cast<int>(x0), static_cast<int>(y0 + y)));
      }
  } else {
    if (TIFFScanlineSize64(h.t) != static_cast<std::uint64_t>(width) * 4) return tiff_error(name, "unexpected TIFF row size", m);
    // Whole strips straight into the image's rows (a row at a time costs
    // the decompressor and the predictor a call per row).
    std::uint32_t rows_per_strip = 0;
    TIFFGetFieldDefaulted(h.t, TIFFTAG_ROWSPERSTRIP, &rows_per_strip);
    rows_per_strip = std::clamp<std::uint32_t>(rows_per_strip, 1, ht);
    const std::uint32_t strips = TIFFNumberOfStrips(h.t);
    if (strips != (ht + rows_per_strip - 1) / rows_per_strip) return tiff_error(name, "unexpected TIFF strip count", m);
    for (std::uint32_t s = 0; s < strips; ++s) {
      const std::uint32_t y0 = s * rows_per_strip, rows = std::min(rows_per_strip, ht - y0);
      const auto want = static_cast<tmsize_t>(rows) * static_cast<tmsize_t>(w) * 4;
      if (TIFFReadEncodedStrip(h.t, s, &out(0, static_cast<int>(y0)), want) != want)
        return tiff_error(name, "cannot decode TIFF rows " + std::to_string(y0) + ".." + std::to_string(y0 + rows - 1), m);
    }
  }
  return out;
}

Expected<std::vector<unsigned char>> encode_float_tiff(const Image<float>& img, const std::string& name, int zip_level) {
  if (img.width <= 0 || img.height <= 0 ||
      img.data.size() != static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height))
    return Error{ErrorCode::kInvalidArgument, name, "empty image, or not width x height samples"};
  if (zip_level < 0 || zip_level > 9) return Error{ErrorCode::kInvalidArgument, "zip_level", "must be 0..9"};
  std::vector<unsigned char> out;
  TiffMem m;
  m.out = &out;
  {
    TiffHandle h(name, "wl", m);  // little-endian whatever the host
    if (!h.t) return tiff_error(name, "cannot encode TIFF", m);
    const auto w = static_cast<std::uint32_t>(img.width), ht = static_cast<std::uint32_t>(img.height);
    const std::uint32_t rows_per_strip = std::max<std::uint32_t>(1, (64u << 10) / (4u * w));
    const bool tags = TIFFSetField(h.t, TIFFTAG_IMAGEWIDTH, w) && TIFFSetField(h.t, TIFFTAG_IMAGELENGTH, ht) &&
                      TIFFSetField(h.t, TIFFTAG_BITSPERSAMPLE, 32) && TIFFSetField(h.t, TIFFTAG_SAMPLESPERPIXEL, 1) &&
                      TIFFSetField(h.t, TIFFTAG_SAMPLEFORMAT, SAMPLEFORMAT_IEEEFP) &&
                      TIFFSetField(h.t, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK) &&
                      TIFFSetField(h.t, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG) &&
                      TIFFSetField(h.t, TIFFTAG_ROWSPERSTRIP, rows_per_strip);
    const bool compression =
        zip_level == 0 ? TIFFSetField(h.t, TIFFTAG_COMPRESSION, COMPRESSION_NONE) != 0
                       : TIFFSetField(h.t, TIFFTAG_COMPRESSION, COMPRESSION_ADOBE_DEFLATE) &&
                             TIFFSetField(h.t, TIFFTAG_PREDICTOR, PREDICTOR_FLOATINGPOINT) &&
                             TIFFSetField(h.t, TIFFTAG_ZIPQUALITY, zip_level);
    if (!tags || !compression) return tiff_error(name, "cannot encode TIFF", m);
    // The predictor works on the row in place: each row goes through a copy.
    std::vector<float> row(static_cast<std::size_t>(w));
    for (std::uint32_t y = 0; y < ht; ++y) {
      std::copy_n(&img(0, static_cast<int>(y)), w, row.data());
      if (TIFFWriteScanline(h.t, row.data(), y, 0) < 0) return tiff_error(name, "cannot encode TIFF", m);
    }
    if (!TIFFFlush(h.t)) return tiff_error(name, "cannot encode TIFF", m);
  }
  if (m.out_of_memory) return Error{ErrorCode::kInternal, name, "out of memory"};
  if (!m.error.empty()) return tiff_error(name, "cannot encode TIFF", m);
  return out;
}

}  // namespace pmd::codec
