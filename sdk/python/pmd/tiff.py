"""A small reader for the float32 TIFF maps pmdd stores (DESIGN.md "Maps").

Enough TIFF for single-channel 32-bit IEEE float images in strips: little-
or big-endian classic TIFF, compression none, LZW or Deflate, predictor
none, horizontal or floating point. pmdd writes its maps with OpenCV
(uncompressed strips); pmd-lab's and other tools' files may use the rest.
So that the SDK needs no TIFF library: Debian's python3-pil and
python3-tifffile would do, but numpy is the one dependency we already have.
Anything else (tiles, BigTIFF, other sample types) is refused by name.
"""

import struct
import zlib

import numpy as np

_TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8, 16: 8}
_TYPE_FORMATS = {1: "B", 3: "H", 4: "I", 6: "b", 8: "h", 9: "i", 16: "Q"}


class TiffError(ValueError):
    """The bytes are not a TIFF this reader takes."""


def _tags(data):
    if len(data) < 8:
        raise TiffError("shorter than a TIFF header")
    order = data[:2]
    if order == b"II":
        e = "<"
    elif order == b"MM":
        e = ">"
    else:
        raise TiffError("not a TIFF (no II/MM byte order mark)")
    magic, ifd = struct.unpack_from(e + "HI", data, 2)
    if magic == 43:
        raise TiffError("BigTIFF is not supported")
    if magic != 42:
        raise TiffError(f"not a TIFF (magic {magic})")
    if ifd + 2 > len(data):
        raise TiffError("the first directory lies past the end")
    (count,) = struct.unpack_from(e + "H", data, ifd)
    if ifd + 2 + 12 * count > len(data):
        raise TiffError("the first directory runs past the end")
    tags = {}
    for k in range(count):
        tag, typ, n = struct.unpack_from(e + "HHI", data, ifd + 2 + 12 * k)
        size = _TYPE_SIZES.get(typ)
        fmt = _TYPE_FORMATS.get(typ)
        if size is None or fmt is None:
            continue  # rationals, ASCII, ...: nothing this reader needs
        at = ifd + 2 + 12 * k + 8
        if size * n > 4:
            (at,) = struct.unpack_from(e + "I", data, at)
        if at + size * n > len(data):
            raise TiffError(f"tag {tag} runs past the end")
        tags[tag] = struct.unpack_from(e + fmt * n, data, at)
    return e, tags


def _one(tags, tag, default=None):
    values = tags.get(tag)
    if values is None:
        if default is None:
            raise TiffError(f"tag {tag} missing")
        return default
    if len(values) != 1:
        raise TiffError(f"tag {tag} must have one value")
    return values[0]


def _lzw_decode(data, expected):
    # TIFF's LZW: MSB-first codes of 9 .. 12 bits, 256 clear, 257 end, and the
    # code width grows one code early (libtiff's "early change").
    out = bytearray()
    padded = bytes(data) + b"\0\0\0"
    total_bits = len(data) * 8
    table = [bytes((i,)) for i in range(256)] + [b"", b""]
    nbits, pos, prev = 9, 0, None
    while pos + nbits <= total_bits and len(out) < expected:
        word = int.from_bytes(padded[pos >> 3:(pos >> 3) + 3], "big")
        code = (word >> (24 - (pos & 7) - nbits)) & ((1 << nbits) - 1)
        pos += nbits
        if code == 257:
            break
        if code == 256:
            del table[258:]
            nbits, prev = 9, None
            continue
        if prev is None:
            if code >= 256:
                raise TiffError("LZW: the first code after a clear is not a literal")
            entry = table[code]
        else:
            if code < len(table):
                entry = table[code]
                table.append(prev + entry[:1])
            elif code == len(table):
                entry = prev + prev[:1]
                table.append(entry)
            else:
                raise TiffError("LZW: code beyond the table")
            if len(table) >= (1 << nbits) - 1 and nbits < 12:
                nbits += 1
        out += entry
        prev = entry
    return bytes(out)


def read_float32_tiff(data):
    """The image of a float32 TIFF as a (rows, columns) numpy float32 array,
    row 0 the file's first (for a pmd map: the smallest y)."""
    data = bytes(data)
    e, tags = _tags(data)
    width = _one(tags, 256)
    height = _one(tags, 257)
    bits = tags.get(258, (1,))
    spp = _one(tags, 277, 1)
    fmt = tags.get(339, (1,))
    if spp != 1 or any(b != 32 for b in bits) or any(f != 3 for f in fmt):
        raise TiffError("must be a single-channel float32 TIFF")
    if 322 in tags or 324 in tags:
        raise TiffError("tiled TIFF is not supported")
    compression = _one(tags, 259, 1)
    predictor = _one(tags, 317, 1)
    rows_per_strip = min(_one(tags, 278, height), height) or height
    offsets = tags.get(273)
    counts = tags.get(279)
    if not offsets or not counts or len(offsets) != len(counts):
        raise TiffError("strip offsets and byte counts missing or of different lengths")
    strips = (height + rows_per_strip - 1) // rows_per_strip
    if len(offsets) != strips:
        raise TiffError(f"{len(offsets)} strips for {strips}")
    row_bytes = width * 4
    pieces = []
    for k, (off, n) in enumerate(zip(offsets, counts)):
        if off + n > len(data):
            raise TiffError(f"strip {k} runs past the end")
        raw = data[off:off + n]
        rows = min(rows_per_strip, height - k * rows_per_strip)
        want = rows * row_bytes
        if compression == 1:
            strip = raw
        elif compression == 5:
            strip = _lzw_decode(raw, want)
        elif compression in (8, 32946):
            try:
                strip = zlib.decompress(raw)
            except zlib.error as err:
                raise TiffError(f"strip {k}: {err}") from err
        else:
            raise TiffError(f"compression {compression} is not supported")
        if len(strip) < want:
            raise TiffError(f"strip {k} holds {len(strip)} bytes, needs {want}")
        pieces.append(_unpredict(strip[:want], rows, width, predictor, e))
    image = np.concatenate(pieces, axis=0) if len(pieces) > 1 else pieces[0]
    return np.ascontiguousarray(image.astype(np.float32, copy=False))


def _unpredict(strip, rows, width, predictor, e):
    if predictor == 1:
        return np.frombuffer(strip, dtype=e + "f4").reshape(rows, width)
    if predictor == 2:
        # Horizontal differencing of the 32-bit samples as integers.
        ints = np.frombuffer(strip, dtype=e + "u4").reshape(rows, width).astype(np.uint64)
        summed = (np.cumsum(ints, axis=1) & 0xFFFFFFFF).astype(np.uint32)
        return summed.view(np.float32)  # native integers, so a native view
    if predictor == 3:
        # Floating point: the bytes of a row differenced, then split into
        # planes by significance (most significant first), whatever the
        # file's byte order.
        b = np.frombuffer(strip, dtype=np.uint8).reshape(rows, width * 4)
        b = np.cumsum(b, axis=1, dtype=np.uint64).astype(np.uint8)
        planes = b.reshape(rows, 4, width).transpose(0, 2, 1)  # [row, x, byte plane]
        return np.ascontiguousarray(planes).view(">f4").reshape(rows, width)
    raise TiffError(f"predictor {predictor} is not supported")
