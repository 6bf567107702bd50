"""The pmd SDK against a real pmdd on simulated hardware.

The fixture starts pmdd itself (the binary named by PMD_PMDD; CTest passes
$<TARGET_FILE:pmdd>) with a fresh state directory and a config that turns
the PLC server and the TCP listener off, so that tests in parallel do not
share ports; only the Unix socket <state>/pmdd.sock stays. Without PMD_PMDD
these tests fail: they do not skip.
"""

import json
import os
import signal
import subprocess
import threading
import time

import grpc
import numpy as np
import pytest

import pmd
from fakes import BreakFirstStreams
from pmd.v1 import common_pb2, measurements_pb2, tool_pb2

WAFER = "sim-300-200"          # 300 mm, 200 MPa film (firmware/hal/sim/sim_wafer.hpp)
MEASURE_TIMEOUT_S = 600        # ~10-20 s each on an idle machine; CI machines are shared
START_TIMEOUT_S = 60


class Daemon:
    def __init__(self, binary, state, log_path):
        self.binary = binary
        self.state = state
        self.socket = os.path.join(state, "pmdd.sock")
        self.target = "unix:" + self.socket
        self.tokens = os.path.join(state, "tokens")
        self.log_path = log_path
        self.process = None

    def start(self, config, env=None):
        with open(self.log_path, "ab") as log:
            self.process = subprocess.Popen([self.binary, "--config", config, "--state-dir", self.state],
                                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
        deadline = time.monotonic() + START_TIMEOUT_S
        # Ready: the socket exists and GetInfo answers.
        while True:
            if self.process.poll() is not None:
                pytest.fail(f"pmdd exited with {self.process.returncode} before it was ready:\n{self.log_tail()}")
            if os.path.exists(self.socket):
                try:
                    with pmd.Client(self.target) as c:
                        c.info(timeout=2)
                    break
                except pmd.PmdError:
                    pass
            if time.monotonic() > deadline:
                self.stop()
                pytest.fail(f"pmdd not ready after {START_TIMEOUT_S} s:\n{self.log_tail()}")
            time.sleep(0.1)

    def stop(self):
        if self.process is None or self.process.poll() is not None:
            return self.process.returncode if self.process else None
        self.process.send_signal(signal.SIGTERM)
        try:
            return self.process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            return "killed after 60 s"

    def log_tail(self, lines=40):
        try:
            with open(self.log_path, errors="replace") as f:
                return "".join(f.readlines()[-lines:])
        except OSError:
            return "(no log)"

    def client(self, role=None, **kwargs):
        return pmd.Client(self.target, token_file=self.tokens, role=role, **kwargs)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    binary = os.environ.get("PMD_PMDD")
    if not binary:
        pytest.fail("PMD_PMDD is not set: it names the pmdd binary these tests start "
                    "(CTest sets it to $<TARGET_FILE:pmdd>)")
    if not (os.path.isfile(binary) and os.access(binary, os.X_OK)):
        pytest.fail(f"PMD_PMDD={binary} is not an executable file")
    root = tmp_path_factory.mktemp("pmdd")
    state = root / "state"
    state.mkdir()
    config = root / "config.json"
    config.write_text(json.dumps({"plc": False, "api": {"tcp": ""}}))
    d = Daemon(binary, str(state), str(root / "pmdd.log"))
    d.start(str(config))
    yield d
    code = d.stop()
    assert code == 0, f"pmdd ended with {code} on SIGTERM:\n{d.log_tail()}"


@pytest.fixture(scope="module")
def operator(daemon):
    with daemon.client("operator") as c:
        yield c


@pytest.fixture(scope="module")
def viewer(daemon):
    with daemon.client("viewer") as c:
        yield c


@pytest.fixture(scope="module")
def measured(daemon, operator):
    """A pre then a post of WAFER, measured once for the tests below, with
    the events seen meanwhile."""
    events = []
    stream = operator.events()
    reader = threading.Thread(target=lambda: events.extend(stream), daemon=True)
    reader.start()
    pre = operator.measurements.measure(WAFER, kind="pre", lot="PYTEST", slot=1, timeout=MEASURE_TIMEOUT_S)
    assert pmd.state_name(pre.state) == "done", f"pre: {pre}\n{daemon.log_tail()}"
    post = operator.measurements.measure(WAFER, kind="post", lot="PYTEST", slot=1, timeout=MEASURE_TIMEOUT_S)
    assert pmd.state_name(post.state) == "done", f"post: {post}\n{daemon.log_tail()}"
    time.sleep(0.5)
    stream.cancel()
    reader.join(timeout=10)
    return {"pre": pre, "post": post, "events": events}


# -- Tool ------------------------------------------------------------------------

def environment_of(pid):
    with open(f"/proc/{pid}/environ", "rb") as f:
        return dict(e.decode(errors="replace").split("=", 1) for e in f.read().split(b"\0") if b"=" in e)


def test_pmdd_sets_its_start_environment_in_its_own_process(daemon, tmp_path):
    """pmdd re-executes itself once, as the same process, with glibc told
    to back large blocks with transparent huge pages and the OpenMP runtime
    limited to one thread (controller/allocator.hpp); an operator's
    GLIBC_TUNABLES naming the tunable or OMP_THREAD_LIMIT stands, and
    PMD_NO_HUGE_PAGES leaves GLIBC_TUNABLES as it was."""
    env = environment_of(daemon.process.pid)  # Popen's pid: the exec kept it
    assert env.get("GLIBC_TUNABLES") == "glibc.malloc.hugetlb=1", env.get("GLIBC_TUNABLES")
    assert env.get("OMP_THREAD_LIMIT") == "1", env.get("OMP_THREAD_LIMIT")
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"plc": False, "api": {"tcp": ""}}))
    for extra, tunables, limit in [({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}, "glibc.malloc.hugetlb=0", "1"),
                                   ({"PMD_NO_HUGE_PAGES": "1"}, None, "1"),
                                   ({"OMP_THREAD_LIMIT": "2"}, "glibc.malloc.hugetlb=1", "2"),
                                   ({"PMD_NO_HUGE_PAGES": "1", "OMP_THREAD_LIMIT": "3"}, None, "3")]:
        state = tmp_path / ("state" + str(len(os.listdir(tmp_path))))
        state.mkdir()
        d = Daemon(daemon.binary, str(state), str(tmp_path / "pmdd.log"))
        base = {k: v for k, v in os.environ.items()
                if k not in ("GLIBC_TUNABLES", "PMD_NO_HUGE_PAGES", "OMP_THREAD_LIMIT")}
        d.start(str(config), env={**base, **extra})
        try:
            got = environment_of(d.process.pid)
            assert got.get("GLIBC_TUNABLES") == tunables, (extra, d.log_tail())
            assert got.get("OMP_THREAD_LIMIT") == limit, (extra, d.log_tail())
        finally:
            assert d.stop() == 0, d.log_tail()


def test_info_without_token(daemon):
    with pmd.Client(daemon.target) as c:  # the tokens file beside the socket
        assert c.role == "admin" and c.token
    with pmd.Client(daemon.target, token="") as c:  # explicitly none
        assert c.token is None
        info = c.info()
    assert info.product == "pmdd" and info.api_major == 1
    assert info.simulated
    assert info.limits.max_chunk_bytes > 0 and info.limits.default_chunk_bytes <= info.limits.max_chunk_bytes
    assert "measurements.fetch_map" in info.capabilities


def test_tokens_file_has_every_role(daemon):
    assert os.stat(daemon.tokens).st_mode & 0o077 == 0, "the tokens file must be 0600"
    with open(daemon.tokens) as f:
        tokens = pmd.parse_tokens(f.read())
    assert set(tokens) == set(pmd.ROLES)
    with daemon.client() as c:
        assert c.role == "admin"  # the highest of the file by default


def test_status_with_a_viewer_token(viewer):
    status = viewer.status()
    assert pmd.tool_state_name(status.state) in ("idle", "ready", "done")
    assert status.time_unix_ms > 0


def test_status_without_or_with_a_wrong_token(daemon):
    for token in ("", "not-a-token"):
        with pmd.Client(daemon.target, token=token) as c:
            with pytest.raises(pmd.PmdError) as e:
                c.status()
        assert e.value.code == grpc.StatusCode.UNAUTHENTICATED
        assert e.value.field == "authorization" and e.value.fault == 0


def test_calibration_list_and_config_get(daemon, viewer):
    calibrations = viewer.calibration.list()
    assert all(c.id for c in calibrations)
    with pytest.raises(pmd.PmdError) as e:
        viewer.config.get()  # the config is the engineer's to read
    assert e.value.code == grpc.StatusCode.PERMISSION_DENIED
    with daemon.client("engineer") as eng:
        config = eng.config.get()
    assert json.loads(config.json) == {"plc": False, "api": {"tcp": ""}}
    assert json.loads(config.effective_json) and config.revision


# -- Recipes ---------------------------------------------------------------------

def builtin_recipe(client):
    names = [r.name for r in client.recipes.list()]
    assert "sim-300" in names, names
    return client.recipes.get_json("sim-300")


def test_put_get_validate_delete_a_recipe(daemon):
    with daemon.client("engineer") as eng:
        recipe = builtin_recipe(eng)
        recipe["name"] = "pytest-300"
        recipe["description"] = "from tests/python"
        put = eng.recipes.put(recipe)
        assert put.name == "pytest-300" and put.version >= 1 and put.created
        again = eng.recipes.put(recipe)  # the same text: nothing new
        assert again.version == put.version and not again.created
        stored = eng.recipes.get("pytest-300")
        assert json.loads(stored.json) == recipe and stored.version == put.version
        assert "pytest-300" in [r.name for r in eng.recipes.list()]
        v = eng.recipes.validate(recipe)
        assert v.valid and json.loads(v.normalized_json)["name"] == "pytest-300"
        with pytest.raises(pmd.PmdError) as e:
            eng.recipes.put(recipe, expected_latest_version=put.version + 7)
        assert e.value.code == grpc.StatusCode.ABORTED
        eng.recipes.delete("pytest-300")
        assert "pytest-300" not in [r.name for r in eng.recipes.list()]
        assert eng.recipes.get("pytest-300", version=put.version).json == stored.json  # versions stay readable
        with pytest.raises(pmd.PmdError) as e:
            eng.recipes.get("pytest-300")
        assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.fault == 402


def test_a_bad_recipe_names_its_field(daemon):
    with daemon.client("engineer") as eng:
        recipe = builtin_recipe(eng)
        recipe["name"] = "pytest-bad"
        recipe.setdefault("fringes", {})["steps"] = 2
        v = eng.recipes.validate(recipe)
        assert not v.valid
        assert v.error.code == 401 and v.error.name == "recipe_invalid"
        assert v.error.field == "recipe.fringes.steps", v.error
        assert v.error.reason
        with pytest.raises(pmd.PmdError) as e:
            eng.recipes.put(recipe)
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
        assert (e.value.fault, e.value.name, e.value.field) == (401, "recipe_invalid", "recipe.fringes.steps")
        assert e.value.action  # what the operator does about it


def test_a_viewer_cannot_put_a_recipe(viewer):
    recipe = builtin_recipe(viewer)
    recipe["name"] = "pytest-viewer"
    with pytest.raises(pmd.PmdError) as e:
        viewer.recipes.put(recipe)
    assert e.value.code == grpc.StatusCode.PERMISSION_DENIED and e.value.field == "authorization"
    with pytest.raises(pmd.PmdError) as e:
        viewer.measurements.start(WAFER, kind="pre")
    assert e.value.code == grpc.StatusCode.PERMISSION_DENIED


# -- Measurements ----------------------------------------------------------------

def test_start_refusals_carry_the_fault(operator):
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.start("", kind="pre")
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.fault == 403
    assert e.value.field == "wafer_id"
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.start(WAFER, recipe="no-such-recipe")
    assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.fault == 402
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.get(10 ** 12)
    assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.fault == 407
    # A repeatability study naming a measurement that is not there.
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.start(WAFER, kind="single", study_of=[10 ** 12])
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert (e.value.fault, e.value.name, e.value.field) == (411, "study_invalid", "study_of")


def test_measure_pre_and_post(measured):
    pre, post = measured["pre"], measured["post"]
    assert pmd.kind_name(pre.kind) == "pre" and pmd.kind_name(post.kind) == "post"
    assert post.id > pre.id and post.HasField("pre_id") and post.pre_id == pre.id
    assert (pre.wafer_id, pre.lot, pre.slot) == (WAFER, "PYTEST", 1)
    assert post.HasField("stress_mean_mpa")
    # The simulated film is 200 MPa; accuracy is tests/accuracy's business,
    # this only checks that the number is the stress and not something else.
    assert 100 < post.stress_mean_mpa < 300, post.stress_mean_mpa
    assert not pre.HasField("stress_mean_mpa")
    assert pre.finished_unix_ms >= pre.started_unix_ms > 0


def test_events_followed_the_measurements(measured):
    events = measured["events"]
    assert events and events[0].type == tool_pb2.EVENT_TYPE_STATE  # the stream starts with the state
    results = [e.measurement_id for e in events if e.type == tool_pb2.EVENT_TYPE_RESULT]
    assert measured["pre"].id in results and measured["post"].id in results
    assert any(e.type == tool_pb2.EVENT_TYPE_PROGRESS and e.measurement_id == measured["pre"].id for e in events)
    sequences = [e.sequence for e in events]
    assert sequences == sorted(sequences)


def test_watch_and_wait_of_an_ended_measurement(viewer, measured):
    post = measured["post"]
    with viewer.measurements.watch(post.id) as stream:
        messages = list(stream)
    assert messages and messages[-1].ended and messages[-1].measurement.id == post.id
    assert viewer.measurements.wait(post.id, timeout=10) == viewer.measurements.get(post.id)


def test_list_results(viewer, measured):
    pre, post = measured["pre"], measured["post"]
    listed = viewer.measurements.list(wafer_id=WAFER)
    ids = [m.id for m in listed]
    assert ids[:2] == [post.id, pre.id]  # newest first
    assert [m.id for m in viewer.measurements.list(wafer_id=WAFER, page_size=1)] == ids  # pages followed
    assert [m.id for m in viewer.measurements.list(wafer_id=WAFER, kind="post")] == [post.id]
    assert [m.id for m in viewer.measurements.list(lot="PYTEST", state="done", limit=1)] == [post.id]
    assert viewer.measurements.list(wafer_id="sim-300-no-such") == []
    page, token = viewer.measurements.list_page(page_size=1, wafer_id=WAFER)
    assert len(page) == 1 and token
    with pytest.raises(pmd.PmdError) as e:
        viewer.measurements.list_page(page_token=token, page_size=1, wafer_id="other")
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.field == "page.page_token"


def test_abort_when_nothing_runs(operator):
    r = operator.measurements.abort()
    assert not r.was_running


def test_summary(viewer, measured):
    for which, names in (("pre", {"height", "slope_x", "slope_y", "curvature_x", "curvature_y", "mean_curvature"}),
                         ("post", {"height", "stress_x", "stress_y", "stress_mean", "height_change",
                                   "mean_curvature_change"})):
        m = measured[which]
        s = viewer.measurements.summary(m.id)
        assert s["measurement"].id == m.id
        assert isinstance(s["summary"], dict) and s["summary"] == json.loads(s["summary_json"])
        assert names <= set(s["maps"]), (which, list(s["maps"]))
        for info in s["maps"].values():
            assert info["grid"].nx > 0 and info["grid"].ny > 0 and info["tiff_bytes"] > 0
    assert not any(n.startswith("stress") for n in viewer.measurements.summary(measured["pre"].id)["maps"])


def result_files(state, mid):
    """{map name: path} of the .tif files under <state>/results/<id>/
    (docs/store.md; a post's stress maps are in its stress/ folder)."""
    found = {}
    for root, _, files in os.walk(os.path.join(state, "results", str(mid))):
        for f in files:
            if f.endswith(".tif"):
                found.setdefault(f[:-4], os.path.join(root, f))
    return found


def test_fetch_every_map_and_compare_with_the_stored_tiffs(daemon, viewer, measured):
    for which in ("pre", "post"):
        mid = measured[which].id
        s = viewer.measurements.summary(mid)
        files = result_files(daemon.state, mid)
        compared = 0
        for name, info in s["maps"].items():
            raw = viewer.measurements.fetch_map(mid, name, "raw")
            assert isinstance(raw, pmd.Map) and raw.values.dtype == np.float32
            assert raw.grid == info["grid"] and raw.values.shape == (info["grid"].ny, info["grid"].nx)
            assert raw.unit == info["unit"]
            assert 0 < raw.valid_fraction() <= 1, name
            tiff = viewer.measurements.fetch_map_bytes(mid, name, "tiff")
            assert len(tiff.data) == info["tiff_bytes"] and tiff.crc32c == info["tiff_crc32c"], name
            decoded = pmd.Map.from_tiff(tiff.data, tiff.grid, tiff.unit, name)
            # The two encodings of one map: the same float32 values, NaN included.
            assert np.array_equal(decoded.values.view(np.uint32), raw.values.view(np.uint32)), name
            if name in files:
                with open(files[name], "rb") as f:
                    assert f.read() == tiff.data, f"{name}: the TIFF served is not the file stored"
                compared += 1
        if which == "post":
            assert {"stress_x", "stress_y", "stress_mean"} <= set(files), files
        assert compared >= 6, (which, sorted(files), list(s["maps"]))
    # Row j = 0 is the smallest y: the stored stress map's first row is the values' first row.
    stress = viewer.measurements.fetch_map(measured["post"].id, "stress_mean")
    centre = stress.values[stress.grid.ny // 2, stress.grid.nx // 2]
    assert 100 < centre < 300, centre


def test_fetch_resumes_after_a_lost_stream(viewer, measured):
    mid = measured["post"].id
    whole = viewer.measurements.fetch_map_bytes(mid, "stress_mean", "raw")
    chunk = 64 * 1024
    assert len(whole.data) > 3 * chunk
    m = viewer.measurements
    real = m._stub.FetchMap
    broken = m._stub.FetchMap = BreakFirstStreams(real, after=2)
    try:
        resumed = m.fetch_map_bytes(mid, "stress_mean", "raw", chunk_bytes=chunk)
    finally:
        m._stub.FetchMap = real
    assert resumed.data == whole.data and resumed.crc32c == whole.crc32c and resumed.streams == 2
    assert [r.offset for r in broken.requests] == [0, 2 * chunk]
    assert resumed.grid == whole.grid and resumed.unit == whole.unit


def test_fetch_from_an_offset(viewer, measured):
    mid = measured["post"].id
    whole = viewer.measurements.fetch_map_bytes(mid, "stress_x", "tiff")
    for held in (1, 12345, len(whole.data) - 1, len(whole.data)):
        got = viewer.measurements.fetch_map_bytes(mid, "stress_x", "tiff", have=whole.data[:held])
        assert got.data == whole.data and got.streams == 1
    with pytest.raises(pmd.PmdError) as e:
        viewer.measurements.fetch_map_bytes(mid, "stress_x", "tiff", have=whole.data + b"\0")
    assert e.value.code == grpc.StatusCode.OUT_OF_RANGE and e.value.field == "offset"
    with pytest.raises(pmd.PmdError) as e:
        viewer.measurements.fetch_map(mid, "no_such_map")
    assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.field == "map"
    with pytest.raises(pmd.PmdError) as e:
        viewer.measurements.fetch_map_bytes(mid, "stress_x", chunk_bytes=64 * 1024 * 1024)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.field == "chunk_bytes"


def test_fetch_frames_of_a_result_without_frames(viewer, measured):
    s = viewer.measurements.summary(measured["pre"].id)
    if s["frames"]:
        frames = list(viewer.measurements.fetch_frames(measured["pre"].id))
        assert [f.name for f in frames] == [f["name"] for f in s["frames"]]
        assert [len(f.data) for f in frames] == [f["bytes"] for f in s["frames"]]
        assert all(f.data[:8] == b"\x89PNG\r\n\x1a\n" for f in frames)
    else:
        with pytest.raises(pmd.PmdError) as e:
            list(viewer.measurements.fetch_frames(measured["pre"].id))
        assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION and e.value.fault == 409, e.value


@pytest.fixture(scope="module")
def with_frames(daemon, operator):
    """A single measurement whose recipe keeps its raw frames: few of them
    (2 periods x 2 axes x 3 steps), so that fetching them all is quick."""
    with daemon.client("engineer") as eng:
        recipe = builtin_recipe(eng)
        recipe.update(name="pytest-frames", kind="single", keep_raw_frames=True,
                      fringes={"periods_u_px": [4224, 264], "periods_v_px": [2376, 144], "steps": 3})
        eng.recipes.put(recipe)
    m = operator.measurements.measure("sim-300-0", recipe="pytest-frames", timeout=MEASURE_TIMEOUT_S)
    assert pmd.state_name(m.state) == "done", f"{m}\n{daemon.log_tail()}"
    return m


def test_fetch_frames(daemon, viewer, with_frames):
    mid = with_frames.id
    listed = viewer.measurements.summary(mid)["frames"]
    assert len(listed) == 12, listed
    frames = list(viewer.measurements.fetch_frames(mid))
    assert [f.index for f in frames] == list(range(len(listed)))
    assert [f.name for f in frames] == [f["name"] for f in listed]
    for f in frames:
        with open(os.path.join(daemon.state, "results", str(mid), f.name), "rb") as stored:
            assert stored.read() == f.data, f.name
        assert f.data[:8] == b"\x89PNG\r\n\x1a\n"
    later = list(viewer.measurements.fetch_frames(mid, frame_index=10))
    assert [f.name for f in later] == [f.name for f in frames[10:]]
    with pytest.raises(pmd.PmdError) as e:
        list(viewer.measurements.fetch_frames(mid, frame_index=len(listed)))
    assert e.value.code == grpc.StatusCode.OUT_OF_RANGE and e.value.field == "frame_index"


def test_fetch_frames_resumes_inside_a_frame(viewer, with_frames):
    mid = with_frames.id
    whole = list(viewer.measurements.fetch_frames(mid))
    chunk = 16 * 1024
    per_frame = [(len(f.data) + chunk - 1) // chunk for f in whole]
    assert per_frame[0] >= 2 and per_frame[1] >= 3
    m = viewer.measurements
    real = m._stub.FetchFrames
    # Lost two chunks into the second frame.
    broken = m._stub.FetchFrames = BreakFirstStreams(real, after=per_frame[0] + 2)
    try:
        resumed = list(m.fetch_frames(mid, chunk_bytes=chunk))
    finally:
        m._stub.FetchFrames = real
    assert [(f.name, f.data) for f in resumed] == [(f.name, f.data) for f in whole]
    assert [(r.frame_index, r.offset) for r in broken.requests] == [(0, 0), (1, 2 * chunk)]


def test_reprocess(daemon, operator, viewer, with_frames):
    """Measurements.Reprocess: the same frames and recipe version give the
    same maps; another version its own judgement; the refusals carry their
    fault."""
    mid = with_frames.id
    with pytest.raises(pmd.PmdError) as e:
        viewer.measurements.reprocess(mid)
    assert e.value.code == grpc.StatusCode.PERMISSION_DENIED
    again = operator.measurements.wait(operator.measurements.reprocess(mid).id, MEASURE_TIMEOUT_S)
    assert pmd.state_name(again.state) == "done", f"{again}\n{daemon.log_tail()}"
    assert again.HasField("reprocessed_from_id") and again.reprocessed_from_id == mid
    assert (again.wafer_id, again.kind, again.recipe_version) == (with_frames.wafer_id, with_frames.kind, with_frames.recipe_version)
    assert viewer.measurements.fetch_map_bytes(again.id, "height").data == viewer.measurements.fetch_map_bytes(mid, "height").data
    with daemon.client("engineer") as eng:
        recipe = eng.recipes.get_json("pytest-frames")
        recipe["limits"] = {"bow_um": {"max": 0.001}}
        v2 = eng.recipes.put(recipe).version
    judged = operator.measurements.wait(operator.measurements.reprocess(mid, recipe_version=v2).id, MEASURE_TIMEOUT_S)
    assert pmd.state_name(judged.state) == "done" and judged.recipe_version == v2
    assert judged.judgement == measurements_pb2.JUDGEMENT_FAIL and with_frames.judgement == measurements_pb2.JUDGEMENT_NONE
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.reprocess(10 ** 12)
    assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.fault == 407
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.reprocess(mid, recipe_version=99)
    assert e.value.code == grpc.StatusCode.NOT_FOUND and e.value.fault == 402


def test_a_retried_start_with_its_request_id_starts_nothing_new(daemon, operator, viewer, with_frames):
    """StartRequest.request_id (capability measurements.start_request_id):
    the same id and request answer the first measurement; the id with
    another request, or a bad id, is refused naming request_id. GetStatus
    names the step while it runs."""
    assert {"measurements.start_request_id", "measurements.request_id_kept"} <= set(viewer.info().capabilities)
    first = operator.measurements.start("sim-300-0", recipe="pytest-frames", request_id="pytest-retry-1")
    steps = set()
    while True:
        s = viewer.status()
        if s.current_measurement_id == first.id and s.step:
            steps.add(s.step)
        if pmd.state_name(viewer.measurements.get(first.id).state) != "running":
            break
        time.sleep(0.05)
    again = operator.measurements.start("sim-300-0", recipe="pytest-frames", request_id="pytest-retry-1")
    assert again.id == first.id
    assert any(step.startswith("capture ") for step in steps), steps
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.start("sim-300-1", recipe="pytest-frames", request_id="pytest-retry-1")
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.field == "request_id"
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.start("sim-300-0", recipe="pytest-frames", request_id="x" * 65)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.field == "request_id"
    done = operator.measurements.wait(first.id, MEASURE_TIMEOUT_S)
    assert pmd.state_name(done.state) == "done", f"{done}\n{daemon.log_tail()}"
    listed = [m.id for m in viewer.measurements.list(wafer_id="sim-300-0")]
    assert listed.count(first.id) == 1 and len([i for i in listed if i > first.id]) == 0


def test_reprocess_of_a_result_without_frames(operator, measured):
    with pytest.raises(pmd.PmdError) as e:
        operator.measurements.reprocess(measured["pre"].id)
    assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION and e.value.fault == 409 and e.value.field == "id"


# -- Compatibility (SPEC.md "Compatibility") -----------------------------------
#
# An older peer is built here from the v1 .proto files with one field
# removed (Measurement.lot, number 3), compiled by protoc at test time into
# a directory of its own and run in a subprocess (its pmd.v1 modules would
# clash with this process's).

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def older_protos(tmp_path):
    import re
    import shutil
    protoc, plugin = shutil.which("protoc"), shutil.which("grpc_python_plugin")
    assert protoc and plugin, "protoc and grpc_python_plugin (scripts/bootstrap.sh) are needed"
    src = tmp_path / "proto" / "pmd" / "v1"
    src.mkdir(parents=True)
    for f in os.listdir(os.path.join(REPO, "protocol", "pmd", "v1")):
        text = open(os.path.join(REPO, "protocol", "pmd", "v1", f)).read()
        if f == "measurements.proto":
            # Only the Measurement message's field 3.
            head, rest = text.split("message Measurement {", 1)
            body, tail = rest.split("\n}\n", 1)
            body, n = re.subn(r"\n  string lot = 3;", "", body)
            assert n == 1, "Measurement.lot not found where expected"
            text = head + "message Measurement {" + body + "\n}\n" + tail
        (src / f).write_text(text)
    out = tmp_path / "older"
    out.mkdir()
    protos = [str(src / f) for f in sorted(os.listdir(src))]
    subprocess.run([protoc, "-I", str(tmp_path / "proto"), "-I", "/usr/include", f"--python_out={out}",
                    f"--grpc_python_out={out}", f"--plugin=protoc-gen-grpc_python={plugin}"] + protos, check=True)
    return out


OLDER_CLIENT = r'''
import json, sys, grpc
from pmd.v1 import measurements_pb2 as m, measurements_pb2_grpc as mg
target, token, mid = sys.argv[1], sys.argv[2], int(sys.argv[3])
stub = mg.MeasurementsStub(grpc.insecure_channel(target))
r = stub.Get(m.GetMeasurementRequest(id=mid), metadata=[("authorization", "Bearer " + token)], timeout=10).measurement
print(json.dumps({"has_lot_field": "lot" in m.Measurement.DESCRIPTOR.fields_by_name, "id": r.id, "wafer_id": r.wafer_id,
                  "slot": r.slot, "kind": r.kind, "state": r.state, "stress_mean_mpa": r.stress_mean_mpa,
                  "pre_id": r.pre_id, "unknown_bytes": len(r.SerializeToString()) - len(m.Measurement(id=r.id).SerializeToString())}))
'''

OLDER_DAEMON = r'''
import sys, time, grpc
from concurrent import futures
from pmd.v1 import common_pb2 as common, measurements_pb2 as m, measurements_pb2_grpc as mg
class Older(mg.MeasurementsServicer):
    def Get(self, request, context):
        return m.GetMeasurementResponse(measurement=m.Measurement(
            id=request.id, wafer_id="W-OLD", slot=5, kind=common.MEASUREMENT_KIND_POST,
            state=2, stress_mean_mpa=123.5, pre_id=request.id - 1))
server = grpc.server(futures.ThreadPoolExecutor(max_workers=2))
mg.add_MeasurementsServicer_to_server(Older(), server)
server.add_insecure_port(sys.argv[1])
server.start()
print("ready", flush=True)
time.sleep(120)
'''


def test_a_client_built_without_a_field_talks_to_this_daemon(tmp_path, daemon, measured):
    older = older_protos(tmp_path)
    post = measured["post"]
    token = open(daemon.tokens).read().split("viewer ")[1].split()[0]
    run = subprocess.run(["/usr/bin/python3", "-c", OLDER_CLIENT, daemon.target, token, str(post.id)],
                         env={"PYTHONPATH": str(older), "PATH": os.environ.get("PATH", "")},
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout)
    assert got["has_lot_field"] is False
    assert got["id"] == post.id and got["wafer_id"] == WAFER and got["slot"] == post.slot
    assert got["state"] == post.state and got["kind"] == post.kind and got["pre_id"] == post.pre_id
    assert got["stress_mean_mpa"] == post.stress_mean_mpa
    assert got["unknown_bytes"] > 0  # the lot arrived as an unknown field and did not disturb the rest


def test_this_client_talks_to_a_daemon_built_without_a_field(tmp_path):
    older = older_protos(tmp_path)
    sock = f"unix:{tmp_path}/older.sock"
    proc = subprocess.Popen(["/usr/bin/python3", "-c", OLDER_DAEMON, sock],
                            env={"PYTHONPATH": str(older), "PATH": os.environ.get("PATH", "")},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        with pmd.Client(sock, token="any-token-the-older-daemon-ignores") as c:
            r = c.measurements.get(42)
        assert r.id == 42 and r.wafer_id == "W-OLD" and r.slot == 5
        assert r.lot == ""  # the field the older daemon does not have: its default
        assert r.stress_mean_mpa == 123.5 and r.pre_id == 41
        assert pmd.state_name(r.state) == "done"
    finally:
        proc.kill()
        proc.wait()
