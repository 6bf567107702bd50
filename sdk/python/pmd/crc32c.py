"""CRC32C (Castagnoli, RFC 3720), the checksum of pmd.v1's chunked transfers.

Reflected polynomial 0x82F63B78, initial value and final value inverted:
the same CRC as pmd::protocol::crc32c() (protocol/src/crc32c.cpp), iSCSI,
ext4 and Google Cloud Storage. Pure Python with tables (slicing-by-8), so
the SDK needs no compiled extension; about 0.2 s per MiB in CPython 3.11.
crc32c_combine() joins the CRCs of two adjacent pieces without reading the
bytes again, which is how a fetch checks the whole object from the chunk
CRCs it has already computed.
"""

import struct

_POLY = 0x82F63B78


def _make_table():
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ _POLY if c & 1 else c >> 1
        table.append(c)
    return tuple(table)


_TABLE = _make_table()


def _slice_tables():
    # Slicing-by-8: table k advances a byte through k more zero bytes, so
    # one step folds eight bytes with eight lookups (about 1.6 times the
    # speed of the byte loop in CPython).
    tables = [_TABLE]
    for _ in range(7):
        prev = tables[-1]
        tables.append(tuple((prev[n] >> 8) ^ _TABLE[prev[n] & 0xFF] for n in range(256)))
    return tables


_T0, _T1, _T2, _T3, _T4, _T5, _T6, _T7 = _slice_tables()
_WORDS = struct.Struct("<Q")


def crc32c_extend(crc, data):
    """The CRC32C of (what gave `crc`) followed by `data`.

    crc32c_extend(crc32c(a), b) == crc32c(a + b); crc32c_extend(0, b) ==
    crc32c(b)."""
    t0, t1, t2, t3, t4, t5, t6, t7 = _T0, _T1, _T2, _T3, _T4, _T5, _T6, _T7
    view = memoryview(data).cast("B")
    whole = len(view) // 8 * 8
    c = crc ^ 0xFFFFFFFF
    for (w,) in _WORDS.iter_unpack(view[:whole]):
        w ^= c
        c = (t7[w & 0xFF] ^ t6[(w >> 8) & 0xFF] ^ t5[(w >> 16) & 0xFF] ^ t4[(w >> 24) & 0xFF]
             ^ t3[(w >> 32) & 0xFF] ^ t2[(w >> 40) & 0xFF] ^ t1[(w >> 48) & 0xFF] ^ t0[w >> 56])
    for byte in view[whole:]:
        c = t0[(c ^ byte) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def crc32c(data):
    """The CRC32C of `data` (bytes, bytearray or memoryview)."""
    return crc32c_extend(0, data)


# crc32c_combine: the CRC register after n zero bytes is a linear map of the
# register before (GF(2)); the map for n bytes is a 32x32 bit matrix built by
# repeated squaring from the one-bit shift, as zlib's crc32_combine does for
# CRC-32. Matrices are lists of 32 column words.

def _gf2_times(mat, vec):
    s = 0
    i = 0
    while vec:
        if vec & 1:
            s ^= mat[i]
        vec >>= 1
        i += 1
    return s


def _gf2_square(mat):
    return [_gf2_times(mat, mat[n]) for n in range(32)]


def crc32c_combine(crc_a, crc_b, len_b):
    """The CRC32C of a + b from crc32c(a), crc32c(b) and len(b)."""
    if len_b <= 0:
        return crc_a
    # The operator for one zero bit, then two, four, ... by squaring.
    odd = [_POLY] + [1 << (n - 1) for n in range(1, 32)]
    even = _gf2_square(odd)   # two zero bits
    odd = _gf2_square(even)   # four zero bits
    while True:
        even = _gf2_square(odd)  # first round: one zero byte
        if len_b & 1:
            crc_a = _gf2_times(even, crc_a)
        len_b >>= 1
        if not len_b:
            break
        odd = _gf2_square(even)
        if len_b & 1:
            crc_a = _gf2_times(odd, crc_a)
        len_b >>= 1
        if not len_b:
            break
    return crc_a ^ crc_b
