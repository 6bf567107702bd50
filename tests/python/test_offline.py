"""The pmd SDK without pmdd: CRC32C, the error model, the tokens file, maps,
the TIFF reader, and the client against a small in-process gRPC server that
breaks streams and chunks on purpose (resumption, CRC checks)."""

import concurrent.futures
import os
import threading

import grpc
import numpy as np
import pytest

import pmd
from fakes import FakeRpcError
from pmd.crc32c import crc32c, crc32c_combine, crc32c_extend
from pmd.tiff import TiffError, read_float32_tiff
from pmd.v1 import (common_pb2, errors_pb2, measurements_pb2, measurements_pb2_grpc, recipes_pb2,
                    recipes_pb2_grpc, tool_pb2, tool_pb2_grpc)

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")


# -- CRC32C ----------------------------------------------------------------

def test_crc32c_rfc3720_vectors():
    assert crc32c(b"123456789") == 0xE3069283
    # RFC 3720 B.4
    assert crc32c(bytes(32)) == 0x8A9136AA
    assert crc32c(b"\xff" * 32) == 0x62A8AB43
    assert crc32c(bytes(range(32))) == 0x46DD794E
    assert crc32c(bytes(range(31, -1, -1))) == 0x113FDB5C
    assert crc32c(b"") == 0


def test_crc32c_extend_and_combine_agree_with_the_whole():
    rng = np.random.default_rng(7)
    for n_a, n_b in [(0, 0), (0, 5), (5, 0), (1, 1), (7, 9), (8, 8), (100, 1000), (4096, 3)]:
        a = rng.integers(0, 256, n_a, dtype=np.uint8).tobytes()
        b = rng.integers(0, 256, n_b, dtype=np.uint8).tobytes()
        assert crc32c_extend(crc32c(a), b) == crc32c(a + b)
        assert crc32c_combine(crc32c(a), crc32c(b), len(b)) == crc32c(a + b)
    assert crc32c(memoryview(b"123456789")) == crc32c(bytearray(b"123456789")) == 0xE3069283


# -- the error model ---------------------------------------------------------

def status_bytes(detail, code=grpc.StatusCode.INVALID_ARGUMENT, prefix="type.googleapis.com/", extra_first=True):
    status = errors_pb2.RpcStatus(code=code.value[0], message=pmd_describe(detail))
    if extra_first:
        # A detail of another type comes first; a client skips it.
        other = status.details.add()
        other.type_url = "type.googleapis.com/google.rpc.DebugInfo"
        other.value = b"\x0a\x03abc"
    any_ = status.details.add()
    any_.type_url = prefix + "pmd.v1.ErrorDetail"
    any_.value = detail.SerializeToString()
    return status.SerializeToString()


def pmd_describe(d):
    head = " ".join(x for x in (str(d.code) if d.code else "", d.name) if x)
    return ": ".join(x for x in (head, d.field, d.reason) if x)


RECIPE_BAD = errors_pb2.ErrorDetail(code=401, name="recipe_invalid", field="recipe.fringes.steps",
                                    reason="must be 3 .. 64, got 2", action="fix the field the message names")


def test_details_decode_from_a_constructed_trailer():
    d = pmd.decode_status_details(status_bytes(RECIPE_BAD))
    assert d == RECIPE_BAD
    # Any type URL prefix: only what follows the last "/" counts.
    assert pmd.decode_status_details(status_bytes(RECIPE_BAD, prefix="example.com/x/")) == RECIPE_BAD
    assert pmd.decode_status_details(b"") is None
    assert pmd.decode_status_details(None) is None
    assert pmd.decode_status_details(b"\xff\xff\xff") is None  # garbage: no detail, no exception
    assert pmd.decode_status_details(errors_pb2.RpcStatus(code=3).SerializeToString()) is None


def test_pmd_error_from_an_rpc_error():
    e = pmd.PmdError.from_rpc_error(FakeRpcError(grpc.StatusCode.INVALID_ARGUMENT, pmd_describe(RECIPE_BAD),
                                                 [("grpc-status-details-bin", status_bytes(RECIPE_BAD))]))
    assert e.code == grpc.StatusCode.INVALID_ARGUMENT and e.code_name == "INVALID_ARGUMENT"
    assert (e.fault, e.name, e.field, e.reason, e.action) == (
        401, "recipe_invalid", "recipe.fringes.steps", "must be 3 .. 64, got 2", "fix the field the message names")
    assert str(e) == "INVALID_ARGUMENT: 401 recipe_invalid: recipe.fringes.steps: must be 3 .. 64, got 2"
    assert not e.is_transport and not e.local

    bare = pmd.PmdError.from_rpc_error(FakeRpcError(grpc.StatusCode.UNAVAILABLE, "connection reset"))
    assert bare.detail is None and bare.fault == 0 and bare.field == "" and bare.is_transport
    # A hardware fault is UNAVAILABLE too, but with its detail: not the transport.
    hw = errors_pb2.ErrorDetail(code=203, name="camera_lost", reason="no frame for 2 s")
    e = pmd.PmdError.from_rpc_error(FakeRpcError(grpc.StatusCode.UNAVAILABLE, "203 camera_lost",
                                                 [("grpc-status-details-bin", status_bytes(hw, extra_first=False))]))
    assert e.fault == 203 and not e.is_transport


# -- roles and the tokens file --------------------------------------------------

TOKENS = "viewer v-123\noperator o-456\n\n# a comment\nengineer e-789\nadmin a-000\nsupervisor s-1\n"


def test_tokens_file_parse_and_choose(tmp_path):
    assert pmd.parse_tokens(TOKENS) == {"viewer": "v-123", "operator": "o-456", "engineer": "e-789",
                                        "admin": "a-000"}  # an unknown role is skipped
    path = tmp_path / "tokens"
    path.write_text(TOKENS)
    assert pmd.read_token_file(path) == ("admin", "a-000")
    assert pmd.read_token_file(path, "viewer") == ("viewer", "v-123")
    assert pmd.read_token_file(path, "ROLE_OPERATOR") == ("operator", "o-456")
    assert pmd.read_token_file(path, common_pb2.ROLE_ENGINEER) == ("engineer", "e-789")
    path.write_text("viewer v-1\noperator o-2\n")
    assert pmd.read_token_file(path) == ("operator", "o-2")
    with pytest.raises(pmd.PmdError) as e:
        pmd.read_token_file(path, "admin")
    assert e.value.field == "role" and e.value.local
    with pytest.raises(pmd.PmdError) as e:
        pmd.read_token_file(path, "root")
    assert e.value.field == "role"
    path.write_text("viewer\n")
    with pytest.raises(pmd.PmdError) as e:
        pmd.read_token_file(path)
    assert e.value.field.endswith("tokens:1")
    with pytest.raises(pmd.PmdError) as e:
        pmd.read_token_file(tmp_path / "missing")
    assert e.value.field == "token_file" and e.value.code == grpc.StatusCode.UNAUTHENTICATED


def test_client_token_choice(tmp_path):
    path = tmp_path / "tokens"
    path.write_text(TOKENS)
    with pmd.Client("unix:" + str(tmp_path / "none.sock"), token_file=path, role="viewer") as c:
        assert c.role == "viewer" and c.metadata() == (("authorization", "Bearer v-123"),)
    with pmd.Client("unix:" + str(tmp_path / "none.sock"), token="given", token_file=path) as c:
        assert c.metadata() == (("authorization", "Bearer given"),)
    # Neither given: the tokens file beside the socket, its highest role.
    with pmd.Client("unix:" + str(tmp_path / "none.sock")) as c:
        assert c.role == "admin" and c.metadata() == (("authorization", "Bearer a-000"),)
    with pmd.Client("unix://" + str(tmp_path / "none.sock"), role="viewer") as c:
        assert c.role == "viewer"
    with pmd.Client("unix:" + str(tmp_path / "none.sock"), token="") as c:
        assert c.metadata() == ()
    # None beside it: no token (and the reason kept for an UNAUTHENTICATED),
    # unless a role was asked for; a TCP target never reads one.
    (tmp_path / "other").mkdir()
    with pmd.Client("unix:" + str(tmp_path / "other" / "none.sock")) as c:
        assert c.metadata() == () and "tokens" in c._token_note
    with pytest.raises(pmd.PmdError) as e:
        pmd.Client("unix:" + str(tmp_path / "other" / "none.sock"), role="viewer")
    assert e.value.field == "token_file"
    with pmd.Client("127.0.0.1:1") as c:
        assert c.metadata() == ()


def test_min_role_from_the_descriptors():
    assert pmd.min_role("Tool.GetInfo") == "public"
    assert pmd.min_role("Tool.GetStatus") == "viewer"
    assert pmd.min_role("Recipes.Put") == "engineer"
    assert pmd.min_role("Measurements.Start") == "operator"
    assert pmd.min_role("Calibration.Activate") == "admin"
    with pytest.raises(pmd.PmdError):
        pmd.min_role("Tool.Reboot")


# -- maps and TIFF -------------------------------------------------------------

def test_map_from_raw_is_ny_by_nx_row_zero_first():
    grid = pmd.Grid(-1.0, -2.0, 0.5, 0.25, 3, 2)
    values = np.array([[0, 1, 2], [10, 11, np.nan]], dtype="<f4")
    m = pmd.Map.from_raw(values.tobytes(), grid, "um", "height", 7)
    assert m.values.shape == (2, 3) and m.values.dtype == np.float32
    assert m.values[0, 2] == 2 and m.values[1, 0] == 10 and np.isnan(m.values[1, 2])
    np.testing.assert_allclose(m.x(), [-1.0, -0.5, 0.0])
    np.testing.assert_allclose(m.y(), [-2.0, -1.75])
    assert m.valid_fraction() == pytest.approx(5 / 6)
    with pytest.raises(pmd.PmdError) as e:
        pmd.Map.from_raw(values.tobytes()[:-4], grid)
    assert e.value.code == grpc.StatusCode.DATA_LOSS


@pytest.mark.parametrize("name", ["lzw.tif", "lzw_pred2.tif", "lzw_pred3.tif", "zip_pred3.tif", "be_none.tif"])
def test_tiff_reader_matches_libtiff(name):
    ref = np.load(os.path.join(DATA, "ref.npy"))
    with open(os.path.join(DATA, name), "rb") as f:
        got = read_float32_tiff(f.read())
    assert got.shape == ref.shape == (23, 37) and got.dtype == np.float32
    # bit for bit, NaN included
    assert np.array_equal(got.view(np.uint32), ref.view(np.uint32))


def test_tiff_reader_long_lzw():
    y, x = np.mgrid[0:199, 0:211].astype(np.float64)
    ref = (np.round(((x - 105) ** 2 + (y - 99) ** 2) * 0.25) / 16).astype(np.float32)
    ref[(x - 105) ** 2 + (y - 99) ** 2 > 95 ** 2] = np.nan
    with open(os.path.join(DATA, "lzw_large.tif"), "rb") as f:
        got = read_float32_tiff(f.read())
    assert np.array_equal(got.view(np.uint32), ref.view(np.uint32))


def test_tiff_reader_refuses_what_it_does_not_read():
    with open(os.path.join(DATA, "lzw.tif"), "rb") as f:
        data = f.read()
    with pytest.raises(TiffError):
        read_float32_tiff(data[:100])
    with pytest.raises(TiffError):
        read_float32_tiff(b"PK\x03\x04" + data[4:])
    grid = pmd.Grid(0, 0, 1, 1, 36, 23)  # one column short of the file
    with pytest.raises(pmd.PmdError) as e:
        pmd.Map.from_tiff(data, grid, name="height")
    assert e.value.field == "height"


# -- the client against a fake daemon -----------------------------------------

TOKEN = "secret-viewer"


def fail(context, code, detail):
    status = errors_pb2.RpcStatus(code=code.value[0], message=pmd_describe(detail))
    status.details.add().Pack(detail)
    context.set_trailing_metadata((("grpc-status-details-bin", status.SerializeToString()),))
    context.abort(code, pmd_describe(detail))


def authorized(context):
    md = dict(context.invocation_metadata())
    if md.get("authorization") != "Bearer " + TOKEN:
        fail(context, grpc.StatusCode.UNAUTHENTICATED,
             errors_pb2.ErrorDetail(field="authorization", reason="not a token of this tool"))


class FakeTool(tool_pb2_grpc.ToolServicer):
    def GetInfo(self, request, context):
        return tool_pb2.GetInfoResponse(product="pmdd", api_major=1, capabilities=["measurements.fetch_map"])

    def GetStatus(self, request, context):
        authorized(context)
        return tool_pb2.GetStatusResponse(state=common_pb2.TOOL_STATE_READY)


class FakeRecipes(recipes_pb2_grpc.RecipesServicer):
    def Put(self, request, context):
        authorized(context)
        fail(context, grpc.StatusCode.INVALID_ARGUMENT, RECIPE_BAD)


class FakeMeasurements(measurements_pb2_grpc.MeasurementsServicer):
    """A 5 x 7 map served in 24-byte chunks; `faults` says what goes wrong
    in which stream: ("break", n) ends the stream UNAVAILABLE after n
    chunks, ("corrupt", n) sends chunk n with a wrong CRC, ("other", 0)
    serves another object (a different object CRC)."""

    def __init__(self):
        grid = common_pb2.Grid(x0_mm=-3, y0_mm=-2, dx_mm=1, dy_mm=1, nx=7, ny=5)
        self.grid = grid
        self.values = (np.arange(35, dtype=np.float32).reshape(5, 7) * 0.5 - 3).astype("<f4")
        self.values[0, 0] = np.nan
        self.raw = self.values.tobytes()
        self.faults = []
        self.requests = []
        self.watch_calls = 0

    def FetchMap(self, request, context):
        authorized(context)
        self.requests.append((request.offset, request.encoding))
        fault = self.faults.pop(0) if self.faults else (None, 0)
        data = self.raw if fault[0] != "other" else self.raw[::-1]
        if request.map != "height":
            fail(context, grpc.StatusCode.NOT_FOUND, errors_pb2.ErrorDetail(field="map", reason="no such map"))
        if request.offset > len(data):
            fail(context, grpc.StatusCode.OUT_OF_RANGE, errors_pb2.ErrorDetail(field="offset", reason="beyond"))
        obj = crc32c(data)
        step = request.chunk_bytes or 24
        offset, sent = request.offset, 0
        while True:
            piece = data[offset:offset + step]
            crc = crc32c(piece)
            if fault == ("corrupt", sent):
                crc ^= 1
            if fault == ("break", sent):
                context.abort(grpc.StatusCode.UNAVAILABLE, "simulated: connection lost")
            last = offset + len(piece) == len(data)
            yield measurements_pb2.FetchMapResponse(
                chunk=common_pb2.Chunk(offset=offset, total_size=len(data), data=piece, crc32c=crc,
                                       object_crc32c=obj, last=last),
                grid=self.grid if sent == 0 else None, unit="um" if sent == 0 else "")
            sent += 1
            offset += len(piece)
            if last:
                return

    def Watch(self, request, context):
        authorized(context)
        self.watch_calls += 1
        if self.watch_calls == 1:
            yield measurements_pb2.MeasurementProgress(id=request.id, progress_percent=10)
            context.abort(grpc.StatusCode.UNAVAILABLE, "simulated: daemon restarting")
        yield measurements_pb2.MeasurementProgress(id=request.id, progress_percent=50)
        yield measurements_pb2.MeasurementProgress(
            id=request.id, ended=True,
            measurement=measurements_pb2.Measurement(id=request.id, state=measurements_pb2.MEASUREMENT_STATE_DONE))


@pytest.fixture
def fake(tmp_path):
    server = grpc.server(concurrent.futures.ThreadPoolExecutor(max_workers=4))
    measurements = FakeMeasurements()
    tool_pb2_grpc.add_ToolServicer_to_server(FakeTool(), server)
    recipes_pb2_grpc.add_RecipesServicer_to_server(FakeRecipes(), server)
    measurements_pb2_grpc.add_MeasurementsServicer_to_server(measurements, server)
    target = "unix:" + str(tmp_path / "fake.sock")
    assert server.add_insecure_port(target) == 1
    server.start()
    client = pmd.Client(target, token=TOKEN)
    yield client, measurements
    client.close()
    server.stop(grace=None)


def test_fake_info_status_and_errors(fake, tmp_path):
    client, _ = fake
    assert client.info().product == "pmdd"
    assert client.status().state == common_pb2.TOOL_STATE_READY
    with pmd.Client(client.target, token="wrong") as bad:
        assert bad.info().api_major == 1  # no token needed
        with pytest.raises(pmd.PmdError) as e:
            bad.status()
    assert e.value.code == grpc.StatusCode.UNAUTHENTICATED and e.value.field == "authorization"
    with pytest.raises(pmd.PmdError) as e:
        client.recipes.put({"name": "x", "fringes": {"steps": 2}})
    assert (e.value.code, e.value.fault, e.value.field) == (grpc.StatusCode.INVALID_ARGUMENT, 401,
                                                            "recipe.fringes.steps")


def test_fake_fetch_whole_map(fake):
    client, server = fake
    m = client.measurements.fetch_map(1, "height")
    assert m.unit == "um" and m.grid == pmd.Grid(-3, -2, 1, 1, 7, 5) and m.values.shape == (5, 7)
    assert np.array_equal(m.values.view(np.uint32), server.values.view(np.uint32))
    assert server.requests == [(0, measurements_pb2.MAP_ENCODING_RAW_F32LE)]


def test_fake_fetch_resumes_after_a_lost_stream(fake):
    client, server = fake
    server.faults = [("break", 2)]
    got = client.measurements.fetch_map_bytes(1, "height", "raw")
    assert got.data == server.raw and got.streams == 2
    assert [r[0] for r in server.requests] == [0, 48]  # resumed where the good bytes ended


def test_fake_fetch_drops_a_bad_chunk_and_resumes(fake):
    client, server = fake
    server.faults = [("corrupt", 3), ("corrupt", 0)]
    got = client.measurements.fetch_map_bytes(1, "height", "raw")
    assert got.data == server.raw and got.crc32c == crc32c(server.raw)
    assert [r[0] for r in server.requests] == [0, 72, 72]


def test_fake_fetch_from_held_bytes(fake):
    client, server = fake
    got = client.measurements.fetch_map_bytes(1, "height", "raw", have=server.raw[:50])
    assert got.data == server.raw and server.requests[0][0] == 50
    # Held bytes that are not the object's: the object CRC32C says so.
    with pytest.raises(pmd.PmdError) as e:
        client.measurements.fetch_map_bytes(1, "height", "raw", have=b"\0" * 50)
    assert e.value.code == grpc.StatusCode.DATA_LOSS and e.value.local
    # All of it held: one empty last chunk confirms size and CRC.
    got = client.measurements.fetch_map_bytes(1, "height", "raw", have=server.raw)
    assert got.data == server.raw


def test_fake_fetch_object_changed_between_streams(fake):
    client, server = fake
    server.faults = [("break", 1), ("other", 0)]
    with pytest.raises(pmd.PmdError) as e:
        client.measurements.fetch_map_bytes(1, "height", "raw")
    assert e.value.code == grpc.StatusCode.DATA_LOSS and "changed" in e.value.reason


def test_fake_fetch_gives_up_without_progress(fake):
    client, server = fake
    server.faults = [("corrupt", 0)] * 10
    with pytest.raises(pmd.PmdError) as e:
        client.measurements.fetch_map_bytes(1, "height", "raw", retries=2)
    assert e.value.code == grpc.StatusCode.DATA_LOSS
    assert len(server.requests) == 3


def test_fake_fetch_errors_are_not_retried(fake):
    client, server = fake
    with pytest.raises(pmd.PmdError) as e:
        client.measurements.fetch_map(1, "nope")
    assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.field == "map"
    with pytest.raises(pmd.PmdError) as e:
        client.measurements.fetch_map_bytes(1, "height", have=b"\0" * 1000)
    assert e.value.code == grpc.StatusCode.OUT_OF_RANGE and e.value.field == "offset"
    assert len(server.requests) == 2


def test_fake_wait_watches_again_after_a_lost_stream(fake):
    client, server = fake
    final = client.measurements.wait(9, timeout=10)
    assert final.id == 9 and final.state == measurements_pb2.MEASUREMENT_STATE_DONE
    assert server.watch_calls == 2


def test_stream_cancel_from_another_thread(fake):
    client, server = fake
    server.watch_calls = 1  # no simulated break
    stream = client.measurements.watch(3)
    first = next(stream)
    assert first.progress_percent == 50
    threading.Timer(0.05, stream.cancel).start()
    rest = list(stream)  # ends quietly once cancelled (or at the final message)
    assert len(rest) <= 1


def test_fake_fetch_resumes_after_a_client_side_break(fake):
    # The helper the live test breaks real streams with, tried on the fake.
    from fakes import BreakFirstStreams
    client, server = fake
    m = client.measurements
    real = m._stub.FetchMap
    broken = m._stub.FetchMap = BreakFirstStreams(real, after=3, streams=2)
    try:
        got = m.fetch_map_bytes(1, "height", "raw", chunk_bytes=16)
    finally:
        m._stub.FetchMap = real
    assert got.data == server.raw and got.streams == 3
    assert [r.offset for r in broken.requests] == [0, 48, 96]
