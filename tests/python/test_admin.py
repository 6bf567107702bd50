"""The admin's services, Calibration and Config, against a live pmdd on
simulated hardware, with a daemon of its own (activating a calibration changes what every later
measurement of that daemon measures with): upload by the admin only, all
or nothing (a damaged chunk, a file that does not validate, one for
another camera store nothing), the same bytes again, List, Activate
refused while a measurement is in flight, measurements recording the
active id, and the activation surviving a restart.

Config.Set: checked as pmdd reads it at start (errors name the JSON path),
the revision guarding against a concurrent change, validate_only, written
to pmdd's config file for its next start.

The calibration file is tests/data/golden/calibration.json: the simulator's own camera
and panel (so it fits the simulated tool), with a screen sag grid.
"""
import hashlib
import json
import os

import grpc
import numpy
import pytest

import pmd
from pmd.v1 import calibration_pb2, common_pb2, measurements_pb2
from test_sdk import Daemon, MEASURE_TIMEOUT_S

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
with open(os.path.join(REPO, "tests", "data", "golden", "calibration.json"), "rb") as f:
    GOLDEN = f.read()


def variant(**changes):
    """The golden file with top-level fields changed: other bytes, other id."""
    doc = json.loads(GOLDEN)
    doc.update(changes)
    return json.dumps(doc, indent=1).encode()


@pytest.fixture(scope="module")
def tool(tmp_path_factory):
    binary = os.environ.get("PMD_PMDD")
    if not binary:
        pytest.fail("PMD_PMDD is not set (CTest sets it to $<TARGET_FILE:pmdd>)")
    root = tmp_path_factory.mktemp("pmdd-cal")
    state = root / "state"
    state.mkdir()
    config = root / "config.json"
    config.write_text(json.dumps({"plc": False, "api": {"tcp": ""}}))
    d = Daemon(binary, str(state), str(root / "pmdd.log"))
    d.config = str(config)
    d.start(d.config)
    yield d
    code = d.stop()
    assert code == 0, f"pmdd ended with {code} on SIGTERM:\n{d.log_tail()}"


def listed(client):
    return {c.id: c for c in client.calibration.list()}


def test_only_the_admin_uploads_and_a_bad_file_stores_nothing(tool):
    for role in ("viewer", "operator", "engineer"):
        with tool.client(role) as c, pytest.raises(pmd.PmdError) as e:
            c.calibration.upload(GOLDEN, label="x")
        assert e.value.code == grpc.StatusCode.PERMISSION_DENIED, role
    with tool.client("admin") as admin:
        before = listed(admin)
        # Not JSON, a field that does not validate, another camera.
        for data, fault, what in ((b"{not json", 304, "calibration"), (variant(format="pmd-calibration/99"), 304, "format"),
                                  (variant(camera=dict(json.loads(GOLDEN)["camera"], width=640)), 305, "camera")):
            with pytest.raises(pmd.PmdError) as e:
                admin.calibration.upload(data, label="bad")
            assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION and e.value.fault == fault, (what, e.value)
        # A chunk damaged on the way: DATA_LOSS, nothing stored.
        stub = admin.calibration._stub
        crc = pmd.crc32c(GOLDEN)
        header = calibration_pb2.UploadCalibrationRequest(header=calibration_pb2.UploadCalibrationHeader(
            label="damaged", total_size=len(GOLDEN), crc32c=crc))
        chunk = calibration_pb2.UploadCalibrationRequest(chunk=common_pb2.Chunk(
            offset=0, total_size=len(GOLDEN), data=GOLDEN, crc32c=crc ^ 1, object_crc32c=crc, last=True))
        with pytest.raises(grpc.RpcError) as e:
            stub.Upload(iter([header, chunk]), metadata=admin.metadata(), timeout=30)
        assert e.value.code() == grpc.StatusCode.DATA_LOSS
        # A stream that ends early: nothing stored.
        half = calibration_pb2.UploadCalibrationRequest(chunk=common_pb2.Chunk(
            offset=0, total_size=len(GOLDEN), data=GOLDEN[:100], crc32c=pmd.crc32c(GOLDEN[:100]), object_crc32c=crc))
        with pytest.raises(grpc.RpcError) as e:
            stub.Upload(iter([header, half]), metadata=admin.metadata(), timeout=30)
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert listed(admin).keys() == before.keys()


def test_upload_list_activate_and_the_id_measurements_record(tool):
    with tool.client("admin") as admin, tool.client("operator") as op:
        first = admin.calibration.upload(GOLDEN, label="golden")
        assert first.created and first.calibration.id == hashlib.sha256(GOLDEN).hexdigest()
        assert not first.calibration.active and first.calibration.label == "golden"
        assert first.calibration.camera and first.calibration.created_unix_ms > 0
        again = admin.calibration.upload(GOLDEN, label="another label")
        assert not again.created and again.calibration.id == first.calibration.id and again.calibration.label == "golden"
        other = admin.calibration.upload(variant(software="pmd test b"), label="b").calibration
        ids = listed(admin)
        assert first.calibration.id in ids and other.id in ids
        assert [c.active for c in ids.values()].count(True) == 1  # the simulator's own geometry, until one is activated

        with pytest.raises(pmd.PmdError) as e:
            op.calibration.activate(first.calibration.id)
        assert e.value.code == grpc.StatusCode.PERMISSION_DENIED
        with pytest.raises(pmd.PmdError) as e:
            admin.calibration.activate("0" * 64)
        assert e.value.code == grpc.StatusCode.NOT_FOUND
        active = admin.calibration.activate(first.calibration.id)
        assert active.active and active.id == first.calibration.id
        assert op.info().active_calibration_id == first.calibration.id

        # In flight: another activation waits for the measurement's end.
        m = op.measurements.start("sim-300-0", kind="single")
        with pytest.raises(pmd.PmdError) as e:
            admin.calibration.activate(other.id)
        assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION and e.value.fault == 405
        done = op.measurements.wait(m.id, MEASURE_TIMEOUT_S)
        assert done.calibration_id == first.calibration.id, done

    with open(os.path.join(tool.state, "audit.log")) as f:
        audit = [json.loads(line) for line in f if line.strip()]
    changes = [(a.get("method"), a.get("role")) for a in audit]
    assert ("Calibration.Upload", "admin") in changes and ("Calibration.Activate", "admin") in changes, audit[-5:]

    # Active across a restart.
    assert tool.stop() == 0
    tool.start(tool.config)
    with tool.client("viewer") as v:
        assert v.info().active_calibration_id == first.calibration.id
        assert listed(v)[first.calibration.id].active


def test_verify_measures_the_reference_sphere_and_changes_no_calibration(tool):
    """Calibration.Verify (docs/calibration.md step 5) on the simulated tool: the
    call places a sphere of the nominal radius on the pins, measures it with a
    calibration and judges it. The golden file without its screen sag is the
    simulator's own geometry, so the radius must come back within the default
    0.1 % and the residual within 0.48 um PV / 0.045 um RMS (the calibration targets of docs/calibration.md).
    The golden file itself (active since the previous test) carries a 0.4 mm
    sag that the simulated panel does not have: the verification must catch it
    (an answer, passed false with the tolerance named, not an error). Bad
    spheres are refused naming the field; a caller that gives up aborts the
    measurement; no verification changes which calibration is active."""
    for role in ("viewer", "operator"):
        with tool.client(role) as c, pytest.raises(pmd.PmdError) as e:
            c.calibration.verify(radius_mm=500, aperture_mm=150)
        assert e.value.code == grpc.StatusCode.PERMISSION_DENIED, role
    golden_id = hashlib.sha256(GOLDEN).hexdigest()
    doc = json.loads(GOLDEN)
    flat = variant(screen=dict(doc["screen"], sag=None), software="pmd test flat")
    with tool.client("admin") as admin:
        flat_id = admin.calibration.upload(flat, label="golden without sag").calibration.id
    with tool.client("engineer") as eng:
        assert eng.info().active_calibration_id == golden_id  # the previous test activated it
        v = eng.calibration.verify(calibration_id=flat_id, radius_mm=500, aperture_mm=150, timeout=MEASURE_TIMEOUT_S)
        measured = json.loads(v.verification_json)["measured"]
        assert v.passed and list(v.exceeded) == [], measured
        assert v.calibration_id == flat_id and v.nominal_radius_mm == 500
        assert abs(v.radius_error_pct) <= 0.1 and v.residual_pv_um <= 0.48 and v.residual_rms_um <= 0.045, measured
        assert v.nodes > 10000, v.nodes
        print(f"verify, the simulator's geometry: R {v.measured_radius_mm:.4f} mm ({v.radius_error_pct:+.5f} %), "
              f"PV {v.residual_pv_um:.4f} um, RMS {v.residual_rms_um:.4f} um, {v.nodes} nodes")
        vj = json.loads(v.verification_json)
        assert vj["format"] == "pmd-verification" and vj["passed"] and vj["calibration"]["sha256"] == flat_id
        assert vj["calibration"]["file"].endswith(flat_id + ".json") and not vj["screen_sag_compensation"]
        # A stored measurement like any other: its record, its summary and the residual map.
        m = eng.measurements.get(v.measurement_id)
        assert m.wafer_id == "reference-sphere" and m.calibration_id == flat_id, m
        assert m.judgement == measurements_pb2.JUDGEMENT_PASS, m
        s = eng.measurements.summary(v.measurement_id)
        assert s["summary"]["verification"]["measured"]["radius_mm"] == v.measured_radius_mm
        residual = eng.measurements.fetch_map(v.measurement_id, "sphere_residual")
        assert residual.unit == "um"
        pv = float(numpy.nanmax(residual.values) - numpy.nanmin(residual.values))
        assert abs(pv - v.residual_pv_um) <= 1e-3 * max(v.residual_pv_um, 1e-3), (pv, v.residual_pv_um)
        # A convex sphere (radius < 0, DESIGN.md's sign) of another size, its
        # apex 4 mm above the support plane (where the reconstruction is anchored).
        x = eng.calibration.verify(calibration_id=flat_id, radius_mm=-800, aperture_mm=120, nominal_z_mm=4.0,
                                   timeout=MEASURE_TIMEOUT_S)
        assert x.passed and x.measured_radius_mm < 0, json.loads(x.verification_json)["measured"]
        assert json.loads(eng.measurements.summary(x.measurement_id)["summary_json"])["options"]["seed_mm"][2] == 4.0

        # The active calibration (empty id): its sag that the panel lacks shows.
        g = eng.calibration.verify(radius_mm=500, aperture_mm=150, timeout=MEASURE_TIMEOUT_S)
        assert g.calibration_id == golden_id
        print(f"verify, the golden file's 0.4 mm sag: R {g.measured_radius_mm:.4f} mm ({g.radius_error_pct:+.5f} %), "
              f"PV {g.residual_pv_um:.4f} um, RMS {g.residual_rms_um:.4f} um, exceeded {list(g.exceeded)}")
        assert not g.passed and len(g.exceeded) > 0, json.loads(g.verification_json)["measured"]
        assert g.residual_rms_um > 3 * v.residual_rms_um, (g.residual_rms_um, v.residual_rms_um)
        assert eng.measurements.get(g.measurement_id).judgement == measurements_pb2.JUDGEMENT_FAIL
        assert eng.info().active_calibration_id == golden_id

        # Refused before anything moves, naming the field.
        before = len(eng.measurements.list(wafer_id="reference-sphere"))
        for fields, field in ((dict(radius_mm=0, aperture_mm=150), "radius_mm"),
                              (dict(radius_mm=500, aperture_mm=0), "aperture_mm"),
                              (dict(radius_mm=60, aperture_mm=150), "radius_mm"),
                              (dict(radius_mm=500, aperture_mm=150, max_rms_um=-1), "max_rms_um"),
                              (dict(radius_mm=500, aperture_mm=150, grid_mm=-0.5), "grid_mm"),
                              (dict(radius_mm=500, aperture_mm=150, nominal_z_mm=float("nan")), "nominal_z_mm")):
            with pytest.raises(pmd.PmdError) as e:
                eng.calibration.verify(**fields)
            assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.fault == 410, (fields, e.value)
            assert e.value.field == field, (fields, e.value)
        with pytest.raises(pmd.PmdError) as e:
            eng.calibration.verify(calibration_id="0" * 64, radius_mm=500, aperture_mm=150)
        assert e.value.fault == 304, e.value
        assert len(eng.measurements.list(wafer_id="reference-sphere")) == before

        # A caller whose deadline passes: the measurement is aborted, the tool ready again.
        with pytest.raises(pmd.PmdError) as e:
            eng.calibration.verify(calibration_id=flat_id, radius_mm=500, aperture_mm=150, timeout=1.0)
        assert e.value.code == grpc.StatusCode.DEADLINE_EXCEEDED, e.value
        latest = eng.measurements.list(wafer_id="reference-sphere", limit=1)[0]
        ended = eng.measurements.wait(latest.id, MEASURE_TIMEOUT_S)
        assert ended.state == measurements_pb2.MEASUREMENT_STATE_ABORTED, ended
        again = eng.calibration.verify(calibration_id=flat_id, radius_mm=500, aperture_mm=150, timeout=MEASURE_TIMEOUT_S)
        assert again.passed
        # List tells each calibration's last verification (the aborted one is not one).
        cals = listed(eng)
        assert cals[flat_id].last_verification.measurement_id == again.measurement_id
        assert cals[flat_id].last_verification.passed
        assert cals[golden_id].last_verification.measurement_id == g.measurement_id
        assert not cals[golden_id].last_verification.passed
        assert list(cals[golden_id].last_verification.exceeded) == list(g.exceeded)


def test_config_set_checks_writes_and_guards_the_revision(tool):
    with tool.client("engineer") as eng, pytest.raises(pmd.PmdError) as e:
        eng.config.set({"plc": False})
    assert e.value.code == grpc.StatusCode.PERMISSION_DENIED
    with open(tool.config) as f:
        on_disk = f.read()
    with tool.client("admin") as admin:
        info = admin.info()
        assert "config.set_live" in info.capabilities and info.api_minor >= 1, info
        got = admin.config.get()
        assert json.loads(got.json) == json.loads(on_disk)
        r0 = got.revision
        for bad, field in (({"plc": False, "bogus": 1}, "config"), ({"capture": {"retries": 99}}, "config.capture.retries"),
                           ({"hardware": {"camera": {"backend": "nope"}}}, "config.hardware.camera.backend"),
                           ({"api": {"tcp": "10.0.0.1:50051", "tls": False}}, "config.api.tls")):
            with pytest.raises(pmd.PmdError) as e:
                admin.config.set(bad)
            assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.field.startswith(field), (bad, e.value)
        with pytest.raises(pmd.PmdError) as e:
            admin.config.set("{not json")
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
        new = dict(json.loads(on_disk), processing={"threads": 1})
        checked = admin.config.set(new, validate_only=True)
        assert list(checked.restart_required) == ["processing"] and checked.revision == r0
        with open(tool.config) as f:
            assert f.read() == on_disk, "validate_only writes nothing"
        done = admin.config.set(new, expected_revision=r0)
        assert done.revision != r0 and list(done.restart_required) == ["processing"]
        with open(tool.config) as f:
            assert json.load(f) == new
        after = admin.config.get()
        assert json.loads(after.json) == new and json.loads(after.effective_json) == json.loads(on_disk)
        # The log's levels and the quota apply at once; processing still
        # waits for the restart.
        live = dict(new, log={"level": "debug", "components": {"api": "info"}}, store={"quota_mb": 5000})
        done = admin.config.set(live, expected_revision=done.revision)
        assert sorted(done.applied) == ["log", "store"] and list(done.restart_required) == ["processing"], done
        effective = json.loads(admin.config.get().effective_json)
        assert effective["log"] == live["log"] and effective["store"] == live["store"]
        assert effective.get("processing") == json.loads(on_disk).get("processing")
        again = admin.config.set(live, validate_only=True)
        assert list(again.applied) == [] and list(again.restart_required) == ["processing"], "nothing left to apply"
        # The log's target is read at start only, also inside a section that
        # otherwise applies at once.
        target = admin.config.set(dict(live, log={"level": "info", "target": "stderr"}), validate_only=True)
        assert sorted(target.applied) == ["log.components", "log.level"] and sorted(target.restart_required) == ["log.target", "processing"], target
        no_log = {k: v for k, v in live.items() if k != "log"}
        done = admin.config.set(no_log)
        assert list(done.applied) == ["log"], done
        whole = admin.config.set(dict(no_log, log={"level": "info", "target": "stderr"}), validate_only=True)
        assert list(whole.applied) == ["log"] and sorted(whole.restart_required) == ["log.target", "processing"], whole
        new = no_log
        with pytest.raises(pmd.PmdError) as e:
            admin.config.set(json.loads(on_disk), expected_revision=r0)
        assert e.value.code == grpc.StatusCode.ABORTED and e.value.field == "expected_revision"
    with open(os.path.join(tool.state, "audit.log")) as f:
        methods = [json.loads(line).get("method") for line in f if line.strip()]
    assert "Config.Set" in methods


def plc_reads(port):
    """Whether a new Modbus TCP connection to the PLC server is served."""
    from pymodbus.client import ModbusTcpClient
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=1)
    try:
        return connection_reads(c)
    finally:
        c.close()


def connection_reads(c):
    """Whether a read of the discrete inputs on connection `c` is answered."""
    try:
        r = c.read_discrete_inputs(0, 6, slave=1)
        return r is not None and not r.isError()
    except Exception:  # pymodbus raises ConnectionException on a closed socket
        return False


def test_config_set_changes_the_plc_while_it_serves_and_refuses_what_a_measurement_would_feel(tmp_path):
    """The PLC's allowlist, timeouts and recipe numbers apply at once
    (docs/config.md): an address taken off the allowlist has its open
    connection closed and new ones refused, without a restart; its address
    and port wait for the next start. While a measurement runs, a key that
    applies at once and would change it (the quota, the PLC's) is refused by
    name and nothing is written; the log's levels and next-start keys are not."""
    from pymodbus.client import ModbusTcpClient
    import socket
    import time
    with socket.socket() as s:  # a free port for the PLC server
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    state = tmp_path / "state"
    state.mkdir()
    config = tmp_path / "config.json"
    base = {"plc": {"port": port}, "api": {"tcp": ""}}
    config.write_text(json.dumps(base))
    d = Daemon(os.environ["PMD_PMDD"], str(state), str(tmp_path / "pmdd.log"))
    d.start(str(config))
    try:
        held = ModbusTcpClient("127.0.0.1", port=port, timeout=1)
        assert connection_reads(held), d.log_tail()
        with d.client("admin") as admin:
            off = dict(base, plc={"port": port, "allowlist": ["10.9.9.9"], "done_timeout_ms": 5000})
            r = admin.config.set(off)
            assert sorted(r.applied) == ["plc.allowlist", "plc.done_timeout_ms"] and list(r.restart_required) == [], r
            deadline = time.monotonic() + 5
            while connection_reads(held) and time.monotonic() < deadline:
                time.sleep(0.1)
            assert not connection_reads(held), "the connection from an address taken off the allowlist stays open"
            assert not plc_reads(port), "a new connection from it is served"
            assert "no longer on the allowlist" in d.log_tail(200)
            effective = json.loads(admin.config.get().effective_json)
            assert effective["plc"] == off["plc"], effective
            on = dict(base, plc={"port": port, "allowlist": ["127.0.0.1"], "recipes": {"1": "sim-300", "2": "sim-150"}})
            r = admin.config.set(on)
            assert sorted(r.applied) == ["plc.allowlist", "plc.done_timeout_ms", "plc.recipes"], r
            assert plc_reads(port), "the allowlist put back is not served without a restart"
            r = admin.config.set(dict(on, plc=dict(on["plc"], port=port + 1, word_order="CDAB")), validate_only=True)
            assert sorted(r.restart_required) == ["plc.port", "plc.word_order"] and list(r.applied) == [], r

            # While a measurement runs.
            with d.client("operator") as op:
                m = op.measurements.start("sim-300-200", kind="single")
                deadline = time.monotonic() + 60
                while pmd.tool_state_name(op.status().state) not in ("capturing", "processing") and time.monotonic() < deadline:
                    time.sleep(0.05)
                with open(config) as f:
                    before = f.read()
                with pytest.raises(pmd.PmdError) as e:
                    admin.config.set(dict(on, store={"quota_mb": 4000}))
                assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION and e.value.fault == 405, e.value
                assert e.value.field == "config.store", e.value  # the section is new: named whole
                with pytest.raises(pmd.PmdError) as e:
                    admin.config.set(dict(on, plc=dict(on["plc"], allowlist=[])))
                assert e.value.field == "config.plc.allowlist", e.value
                with open(config) as f:
                    assert f.read() == before, "a refused Set wrote the file"
                r = admin.config.set(dict(on, log={"level": "debug"}, processing={"threads": 1}))
                assert list(r.applied) == ["log"] and list(r.restart_required) == ["processing"], r
                done = op.measurements.wait(m.id, MEASURE_TIMEOUT_S)
                assert pmd.state_name(done.state) == "done", f"{done}\n{d.log_tail()}"
    finally:
        held.close()
        assert d.stop() == 0, d.log_tail()


def test_fit_is_an_engineers_and_names_the_view_it_cannot_use(tool):
    """Calibration.Fit from Python (the whole procedure is sdk_pmdctl_calibrate's):
    below engineer it is refused; views that do not exist are refused by
    name with 412 and nothing is stored."""
    for role in ("viewer", "operator"):
        with tool.client(role) as c, pytest.raises(pmd.PmdError) as e:
            c.calibration.fit([1, 2, 3])
        assert e.value.code == grpc.StatusCode.PERMISSION_DENIED, role
    with tool.client("engineer") as eng:
        before = len(eng.calibration.list())
        with pytest.raises(pmd.PmdError) as e:
            eng.calibration.fit([10**9, 2, 3])
        assert (e.value.fault, e.value.name, e.value.field) == (412, "calibration_views_invalid", "view_ids[0]")
        with pytest.raises(pmd.PmdError) as e:
            eng.calibration.fit([1, 2])
        assert (e.value.fault, e.value.field) == (412, "view_ids")
        with pytest.raises(pmd.PmdError) as e:
            eng.calibration.fit_camera([10**9], check_only=True)
        assert (e.value.fault, e.value.field) == (412, "view_ids[0]")
        assert len(eng.calibration.list()) == before
