#!/usr/bin/python3
"""The C API called as integrators call it: Python ctypes on libpmd_sdk_c.so,
no compiled glue (the way LabVIEW's Call Library Function node and C#'s
P/Invoke reach it: the structs of pmd.h declared field by field), for a
whole session against a live pmdd.

- a bad token and a bad argument, each with its code and message;
- a recipe put, a pre and a post of sim-300-200 with it: 200 MPa;
- a listing by wafer id (newest first);
- every map of the post fetched as the stored TIFF and compared bit for
  bit with the file in the store;
- a fetch stopped by its chunk callback after the first chunk, then
  resumed to the end: the same bytes;
- an abort of a running measurement: aborted with 601.

    check_ctypes.py LIBPMD_SDK_C PMDD
"""
import ctypes as C
import json
import os
import shutil
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "common"))
from daemon_checks import Checks, launch_pmdd, stop_pmdd  # noqa: E402

LIB, PMDD = sys.argv[1], sys.argv[2]
CHECKS = Checks()
check = CHECKS.check

PMD_OK, PMD_E_INVALID_ARGUMENT, PMD_E_UNAUTHENTICATED, PMD_E_CANCELLED, PMD_E_MEASUREMENT_FAILED = 0, 1, 3, 12, 13
PMD_KIND_SINGLE, PMD_KIND_PRE, PMD_KIND_POST = 1, 2, 3
PMD_MEAS_DONE, PMD_MEAS_ABORTED = 2, 4
PMD_ENCODING_TIFF = 1


class Error(C.Structure):
    _fields_ = [("code", C.c_int), ("grpc_code", C.c_int), ("fault_code", C.c_uint32), ("fault_name", C.c_char * 64),
                ("field", C.c_char * 256), ("reason", C.c_char * 1024), ("action", C.c_char * 512), ("message", C.c_char * 2048)]


class Measurement(C.Structure):
    _fields_ = [("id", C.c_int64), ("wafer_id", C.c_char * 40), ("lot", C.c_char * 24), ("slot", C.c_uint32), ("kind", C.c_int),
                ("recipe_name", C.c_char * 72), ("recipe_version", C.c_uint32), ("state", C.c_int), ("state_name", C.c_char * 16),
                ("error_code", C.c_uint32), ("error_name", C.c_char * 64), ("error_message", C.c_char * 1024),
                ("started_unix_ms", C.c_int64), ("finished_unix_ms", C.c_int64), ("has_stress", C.c_int), ("has_shape", C.c_int),
                ("stress_mean_mpa", C.c_double), ("stress_x_center_mpa", C.c_double), ("stress_y_center_mpa", C.c_double),
                ("bow_um", C.c_double), ("warp_um", C.c_double), ("radius_m", C.c_double), ("judgement", C.c_int), ("pre_id", C.c_int64)]


class Filter(C.Structure):
    _fields_ = [("wafer_id", C.c_char_p), ("lot", C.c_char_p), ("recipe_name", C.c_char_p), ("state", C.c_int), ("kind", C.c_int),
                ("started_from_unix_ms", C.c_int64), ("started_to_unix_ms", C.c_int64)]


class Grid(C.Structure):
    _fields_ = [("x0_mm", C.c_double), ("y0_mm", C.c_double), ("dx_mm", C.c_double), ("dy_mm", C.c_double),
                ("nx", C.c_uint32), ("ny", C.c_uint32), ("unit", C.c_char * 16)]


class MapInfo(C.Structure):
    _fields_ = [("name", C.c_char * 64), ("grid", Grid), ("tiff_bytes", C.c_uint64)]


CHUNK_FN = C.CFUNCTYPE(C.c_int, C.c_void_p, C.c_uint64, C.c_uint64)

lib = C.CDLL(LIB)
P = C.c_void_p
for name, args in {
    "pmd_connect": [C.c_char_p, C.c_char_p, C.c_char_p, C.c_char_p, C.POINTER(P)],
    "pmd_get_status": [P, C.c_void_p],
    "pmd_last_error": [C.POINTER(Error)],
    "pmd_start": [P, C.c_char_p, C.c_char_p, C.c_uint32, C.c_int, C.c_char_p, C.POINTER(C.c_int64)],
    "pmd_wait": [P, C.c_int64, C.c_int32, C.POINTER(Measurement)],
    "pmd_get_measurement": [P, C.c_int64, C.POINTER(Measurement)],
    "pmd_abort": [P, C.c_int64],
    "pmd_recipe_put": [P, C.c_char_p, C.POINTER(C.c_uint32)],
    "pmd_list_measurements": [P, C.POINTER(Filter), C.POINTER(Measurement), C.c_size_t, C.POINTER(C.c_size_t)],
    "pmd_list_maps": [P, C.c_int64, C.POINTER(MapInfo), C.c_size_t, C.POINTER(C.c_size_t)],
    "pmd_fetch_map_tiff": [P, C.c_int64, C.c_char_p, C.c_void_p, C.c_size_t, C.POINTER(C.c_size_t)],
    "pmd_transfer_new": [C.c_int, C.c_uint32, C.POINTER(P)],
    "pmd_fetch_map_resume": [P, C.c_int64, C.c_char_p, P, CHUNK_FN, C.c_void_p],
    "pmd_transfer_state": [P, C.POINTER(C.c_uint64), C.POINTER(C.c_uint64), C.POINTER(C.c_int)],
    "pmd_transfer_copy": [P, C.c_void_p, C.c_size_t, C.POINTER(C.c_size_t)],
}.items():
    f = getattr(lib, name)
    f.argtypes = args
    f.restype = C.c_int
lib.pmd_close.argtypes = [P]
lib.pmd_close.restype = None
lib.pmd_transfer_free.argtypes = [P]
lib.pmd_transfer_free.restype = None
lib.pmd_version.restype = C.c_char_p
lib.pmd_last_error_message.restype = C.c_char_p


def last_error():
    e = Error()
    lib.pmd_last_error(C.byref(e))
    return e


def message():
    return lib.pmd_last_error_message().decode()


class Daemon:
    def __init__(self):
        self.work = tempfile.mkdtemp(prefix="pmd-ctypes-", dir="/tmp")
        self.state = os.path.join(self.work, "state")
        self.sock = os.path.join(self.work, "pmdd.sock")
        self.proc, self.log = launch_pmdd(PMDD, self.work, {"plc": False, "api": {"tcp": "", "unix_socket": self.sock}})
        self.target = ("unix:" + self.sock).encode()
        self.tokens = os.path.join(self.state, "tokens").encode()
        deadline = time.time() + 60
        while not os.path.exists(os.path.join(self.state, "tokens")) or not os.path.exists(self.sock):
            if self.proc.poll() is not None or time.time() > deadline:
                raise RuntimeError("pmdd did not come up: " + open(self.log.name).read()[-2000:])
            time.sleep(0.2)

    def stored(self, mid):
        """Every map of result `mid` as the store has it: name -> file bytes."""
        out = {}
        d = os.path.join(self.state, "results", str(mid))
        for sub in ("", "stress", "study"):
            s = os.path.join(d, sub, "summary.json")
            if not os.path.exists(s):
                continue
            with open(s) as f:
                for name, m in json.load(f)["maps"].items():
                    with open(os.path.join(d, sub, m["file"]), "rb") as g:
                        out[name] = g.read()
        return out

    def stop(self):
        rc = stop_pmdd(self.proc)
        check(rc == 0, "pmdd ended on SIGTERM with 0 (%s)" % rc)
        self.log.close()
        shutil.rmtree(self.work, ignore_errors=True)


def connect(d, token=None, role=None):
    c = P()
    rc = lib.pmd_connect(d.target, token, None if token else d.tokens, role, C.byref(c))
    return rc, c


def measure(c, kind, recipe=b"ctypes-300"):
    mid = C.c_int64()
    rc = lib.pmd_start(c, b"sim-300-200", b"LOT-CT", 5, kind, recipe, C.byref(mid))
    if rc != PMD_OK:
        raise RuntimeError("start: %d %s" % (rc, message()))
    m = Measurement()
    rc = lib.pmd_wait(c, mid.value, 600000, C.byref(m))
    return rc, m


def main():
    check(lib.pmd_version().decode() != "", "pmd_version: %s" % lib.pmd_version().decode())
    d = Daemon()
    try:
        # A bad token: connecting works (GetInfo is public), the first call
        # that needs a role says why it is refused.
        rc, bad = connect(d, token=b"not-a-token")
        check(rc == PMD_OK, "connect with any token (GetInfo is public): %d %s" % (rc, message()))
        status = C.create_string_buffer(4096)  # pmd_tool_status, opaque here
        rc = lib.pmd_get_status(bad, status)
        e = last_error()
        check(rc == PMD_E_UNAUTHENTICATED and e.code == rc and "token" in message(),
              "a bad token: PMD_E_UNAUTHENTICATED with its message (%d, %s)" % (rc, message()))
        lib.pmd_close(bad)

        rc, c = connect(d, role=b"engineer")
        check(rc == PMD_OK, "connect as engineer through the tokens file: %s" % message())
        # A bad argument: the field named, nothing started.
        mid = C.c_int64(-1)
        rc = lib.pmd_start(c, b"W1", None, 0, 7, None, C.byref(mid))
        e = last_error()
        check(rc == PMD_E_INVALID_ARGUMENT and e.field == b"kind" and mid.value == -1,
              "a bad kind: PMD_E_INVALID_ARGUMENT naming kind (%d, %s)" % (rc, message()))
        rc = lib.pmd_start(c, b"", None, 0, PMD_KIND_SINGLE, None, C.byref(mid))
        e = last_error()
        check(rc == PMD_E_INVALID_ARGUMENT and b"wafer_id" in e.field and e.fault_code > 0,
              "an empty wafer id: refused by pmdd naming wafer_id, with its fault (%d, %d %s)" % (rc, e.fault_code, message()))

        recipe = json.dumps({"name": "ctypes-300", "substrate": {"material": "si100", "thickness_um": 775},
                             "film": {"thickness_nm": 500}, "wafer": {"diameter_mm": 300}}).encode()
        version = C.c_uint32()
        rc = lib.pmd_recipe_put(c, recipe, C.byref(version))
        check(rc == PMD_OK and version.value >= 1, "the recipe is put: version %d (%s)" % (version.value, message()))

        rc, pre = measure(c, PMD_KIND_PRE)
        check(rc == PMD_OK and pre.state == PMD_MEAS_DONE, "the pre is done (%d %s)" % (rc, message()))
        rc, post = measure(c, PMD_KIND_POST)
        check(rc == PMD_OK and post.state == PMD_MEAS_DONE and post.pre_id == pre.id, "the post is done, paired with the pre")
        check(post.has_stress and abs(post.stress_mean_mpa - 200.0) <= 2.0, "the post's stress is 200 MPa within 1 %%: %r" % post.stress_mean_mpa)

        # A listing by wafer id, newest first.
        f = Filter(wafer_id=b"sim-300-200")
        recs = (Measurement * 8)()
        n = C.c_size_t()
        rc = lib.pmd_list_measurements(c, C.byref(f), recs, 8, C.byref(n))
        check(rc == PMD_OK and [recs[i].id for i in range(n.value)] == [post.id, pre.id],
              "listing by wafer id: the post, then the pre (%s)" % [recs[i].id for i in range(n.value)])

        # Every map, bit for bit with the store's file.
        stored = d.stored(post.id)
        maps = (MapInfo * 64)()
        rc = lib.pmd_list_maps(c, post.id, maps, 64, C.byref(n))
        names = [maps[i].name.decode() for i in range(n.value)]
        check(rc == PMD_OK and sorted(names) == sorted(stored), "the maps listed are the store's: %d maps" % len(names))
        same = 0
        for i in range(n.value):
            size = C.c_size_t()
            buf = C.create_string_buffer(maps[i].tiff_bytes)
            rc = lib.pmd_fetch_map_tiff(c, post.id, maps[i].name, buf, len(buf), C.byref(size))
            same += rc == PMD_OK and buf.raw[:size.value] == stored.get(maps[i].name.decode())
        check(same == len(names) and same > 0, "every map fetched is its stored TIFF, bit for bit: %d of %d" % (same, len(names)))

        # Interrupted after the first chunk, then resumed.
        t = P()
        check(lib.pmd_transfer_new(PMD_ENCODING_TIFF, 64 * 1024, C.byref(t)) == PMD_OK, "a transfer of 64 KiB chunks")
        chunks = []

        @CHUNK_FN
        def stop_after_one(_user, held, total):
            chunks.append((held, total))
            return 1

        rc = lib.pmd_fetch_map_resume(c, post.id, b"height", t, stop_after_one, None)
        held, total, complete = C.c_uint64(), C.c_uint64(), C.c_int()
        lib.pmd_transfer_state(t, C.byref(held), C.byref(total), C.byref(complete))
        check(rc == PMD_E_CANCELLED and 0 < held.value < total.value and not complete.value,
              "stopped by its callback after one chunk: %d of %d bytes (%d)" % (held.value, total.value, rc))
        rc = lib.pmd_fetch_map_resume(c, post.id, b"height", t, CHUNK_FN(), None)
        lib.pmd_transfer_state(t, C.byref(held), C.byref(total), C.byref(complete))
        buf = C.create_string_buffer(held.value)
        size = C.c_size_t()
        lib.pmd_transfer_copy(t, buf, len(buf), C.byref(size))
        check(rc == PMD_OK and complete.value and buf.raw[:size.value] == stored["height"],
              "resumed to the end: the stored height.tif, bit for bit (%d bytes)" % size.value)
        rc = lib.pmd_fetch_map_resume(c, pre.id, b"height", t, CHUNK_FN(), None)
        check(rc == PMD_E_INVALID_ARGUMENT and last_error().field == b"transfer", "a transfer is for one map: %s" % message())
        lib.pmd_transfer_free(t)

        # An abort.
        mid = C.c_int64()
        rc = lib.pmd_start(c, b"sim-300-80", None, 0, PMD_KIND_SINGLE, None, C.byref(mid))
        time.sleep(0.5)
        rc_abort = lib.pmd_abort(c, mid.value)
        m = Measurement()
        rc = lib.pmd_wait(c, mid.value, 120000, C.byref(m))
        check(rc_abort == PMD_OK and rc == PMD_E_MEASUREMENT_FAILED and m.state == PMD_MEAS_ABORTED and m.error_code == 601 and
              last_error().fault_code == 601, "an abort: aborted with 601 (%d, %s)" % (rc, message()))
        lib.pmd_close(c)
    finally:
        d.stop()
    CHECKS.finish()


if __name__ == "__main__":
    main()
