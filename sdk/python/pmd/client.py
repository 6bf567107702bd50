"""pmd.Client: the tool's gRPC API (package pmd.v1, protocol/SPEC.md) for Python.

    import pmd
    with pmd.Client("unix:/var/lib/pmdd/pmdd.sock")  # the tokens file beside the socket as tool:
        m = tool.measurements.measure("W-0042", recipe="oxide-300", lot="LOT-7", slot=3, timeout=300)
        stress = tool.measurements.fetch_map(m.id, "stress_mean")

Every failed call raises pmd.PmdError (pmd/errors.py). Records and
responses are the pmd.v1 protobuf messages (pmd.v1.measurements_pb2 ...);
maps are pmd.Map with numpy values.
"""

import json
import os
import time

import grpc

from pmd.crc32c import crc32c, crc32c_combine
from pmd.errors import PmdError
from pmd import tls
from pmd.maps import Grid, Map
from pmd.tokens import read_token_file, role_name
from pmd.v1 import (calibration_pb2, calibration_pb2_grpc, common_pb2, config_pb2, config_pb2_grpc,
                    measurements_pb2, measurements_pb2_grpc, recipes_pb2, recipes_pb2_grpc, tool_pb2,
                    tool_pb2_grpc)

DEFAULT_TARGET = "unix:/var/lib/pmdd/pmdd.sock"
# SPEC.md "Deadlines": unary calls never wait for the hardware.
DEFAULT_TIMEOUT = 10.0
# One stream of a fetch (a 601 x 601 map is two 1 MiB chunks); a lost or
# slow stream is resumed, not waited for.
DEFAULT_FETCH_TIMEOUT = 60.0
DEFAULT_FETCH_RETRIES = 5

_KINDS = {"single": common_pb2.MEASUREMENT_KIND_SINGLE, "pre": common_pb2.MEASUREMENT_KIND_PRE,
          "post": common_pb2.MEASUREMENT_KIND_POST}
_STATES = {"running": measurements_pb2.MEASUREMENT_STATE_RUNNING, "done": measurements_pb2.MEASUREMENT_STATE_DONE,
           "failed": measurements_pb2.MEASUREMENT_STATE_FAILED, "aborted": measurements_pb2.MEASUREMENT_STATE_ABORTED,
           "purged": measurements_pb2.MEASUREMENT_STATE_PURGED}
_ENCODINGS = {"tiff": measurements_pb2.MAP_ENCODING_TIFF, "raw": measurements_pb2.MAP_ENCODING_RAW_F32LE}
_TOOL_STATES = {v: k for k, v in {"idle": common_pb2.TOOL_STATE_IDLE, "ready": common_pb2.TOOL_STATE_READY,
                                  "loading": common_pb2.TOOL_STATE_LOADING,
                                  "capturing": common_pb2.TOOL_STATE_CAPTURING,
                                  "processing": common_pb2.TOOL_STATE_PROCESSING,
                                  "done": common_pb2.TOOL_STATE_DONE, "error": common_pb2.TOOL_STATE_ERROR,
                                  "aborting": common_pb2.TOOL_STATE_ABORTING}.items()}
_EVENT_TYPES = {"state": tool_pb2.EVENT_TYPE_STATE, "progress": tool_pb2.EVENT_TYPE_PROGRESS,
                "warning": tool_pb2.EVENT_TYPE_WARNING, "result": tool_pb2.EVENT_TYPE_RESULT,
                "lost": tool_pb2.EVENT_TYPE_LOST}


def socket_path(target):
    """The file of a gRPC "unix:" target ("unix:/run/x.sock",
    "unix:///run/x.sock", "unix:rel.sock"); None for a TCP one."""
    if not target.startswith("unix:"):
        return None
    path = target[len("unix:"):]
    return "/" + path.lstrip("/") if path.startswith("//") else path


def _enum(value, names, field):
    """An enum number from a name of `names`, a number, or None (0)."""
    if value is None:
        return 0
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    key = str(value).strip().lower()
    if key in names:
        return names[key]
    raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, field,
                               f"must be one of {', '.join(names)}, got {value!r}")


def _name(number, names):
    # proto3 enums are open: a number this SDK does not know is "other",
    # never taken for the default (SPEC.md "Compatibility").
    for key, n in names.items():
        if n == number:
            return key
    return "unspecified" if number == 0 else f"other({number})"


def kind_name(kind):
    """"single", "pre", "post" of a pmd.v1.MeasurementKind number."""
    return _name(kind, _KINDS)


def state_name(state):
    """"running", "done", "failed", "aborted", "purged" of a pmd.v1.MeasurementState number."""
    return _name(state, _STATES)


def tool_state_name(state):
    """"idle", "ready", ... of a pmd.v1.ToolState number."""
    return _TOOL_STATES.get(state, "unspecified" if state == 0 else f"other({state})")


def min_role(method):
    """The least role of a method, "Service.Method" ("Recipes.Put" ->
    "engineer"; "public" for Tool.GetInfo), read from the (pmd.v1.min_role)
    option of the .proto files, as the daemon reads it."""
    service, _, name = method.partition(".")
    for module in (tool_pb2, recipes_pb2, measurements_pb2, calibration_pb2, config_pb2):
        svc = module.DESCRIPTOR.services_by_name.get(service)
        if svc is not None and name in svc.methods_by_name:
            role = svc.methods_by_name[name].GetOptions().Extensions[common_pb2.min_role]
            return "public" if role == common_pb2.ROLE_PUBLIC else role_name(role)
    raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "method", f"no method {method!r} in pmd.v1")


def _json_text(recipe):
    return recipe if isinstance(recipe, str) else json.dumps(recipe)


class Stream:
    """A server stream (events, a measurement's progress) as an iterator.

    cancel() ends it from any thread (the iteration then simply stops); as a
    context manager it is cancelled on leaving. Errors are PmdError."""

    def __init__(self, call):
        self._call = call
        self._cancelled = False

    def __iter__(self):
        return self

    def __next__(self):
        try:
            return next(self._call)
        except grpc.RpcError as e:
            if self._cancelled and e.code() == grpc.StatusCode.CANCELLED:
                raise StopIteration from None
            raise PmdError.from_rpc_error(e) from e

    def cancel(self):
        self._cancelled = True
        self._call.cancel()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cancel()
        return False


class _Assembler:
    """One byte object as its chunks arrive (SPEC.md "Chunked transfers"):
    keeps only chunks that start where the held bytes end and whose CRC32C
    matches, so that `len(data)` is always the offset to resume from, and
    checks the object's size and CRC32C at the end."""

    def __init__(self, what, have=b""):
        self.what = what
        self.data = bytearray(have)
        self.crc = crc32c(have)
        self.total = None
        self.object_crc = None
        self.complete = False

    def add(self, chunk):
        """True: taken. False: dropped (wrong offset or CRC); resume from len(data)."""
        if self.total is None:
            self.total, self.object_crc = chunk.total_size, chunk.object_crc32c
        elif chunk.total_size != self.total or chunk.object_crc32c != self.object_crc:
            # The objects of a done result never change: this one did (purged
            # and remade?), so the bytes held are not its bytes.
            raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, self.what,
                                       "the object changed between streams (size or object CRC32C differs)")
        if chunk.offset != len(self.data):
            return False
        data = chunk.data
        crc = crc32c(data)
        if crc != chunk.crc32c:
            return False
        if len(self.data) + len(data) > self.total:
            raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, self.what,
                                       f"chunks run past the object's size {self.total}")
        self.crc = crc32c_combine(self.crc, crc, len(data))
        self.data += data
        if chunk.last:
            self.finish()
        return True

    def finish(self):
        if len(self.data) != self.total:
            raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, self.what,
                                       f"the last chunk ends at {len(self.data)}, the object has {self.total} bytes")
        if self.crc != self.object_crc:
            raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, self.what,
                                       f"object CRC32C {self.crc:08x}, the daemon's {self.object_crc:08x}")
        self.complete = True


def _resumable(e):
    """A stream failure that a new stream from the held offset may cure."""
    return e.code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED) and e.detail is None


class FetchedObject:
    """The bytes of a fetched map (and what the stream said about them)."""

    def __init__(self, data, crc32c_, grid, unit, streams):
        self.data = data
        self.crc32c = crc32c_
        self.grid = grid
        self.unit = unit
        self.streams = streams  # how many streams it took (1 without a resume)


class Frame:
    """One raw frame of FetchFrames: its index, name ("frames/frame_000.png")
    and its PNG bytes, checked."""

    def __init__(self, index, name, data):
        self.index = index
        self.name = name
        self.data = data

    def __repr__(self):
        return f"Frame({self.index}, {self.name!r}, {len(self.data)} bytes)"


class Client:
    """A connection to one pmdd.

    target      "unix:/path/pmdd.sock" (local; the socket's permissions decide
                who may connect) or "host:port" (default 127.0.0.1:50051)
    token       the bearer token ("": none, and no tokens file read); else
    token_file  pmdd's tokens file (`ROLE TOKEN` lines), whose token of
                `role` is used, or the highest role's when role is None;
                neither given and target a Unix socket: the tokens file
                beside the socket (pmdd's <state-dir>/tokens), as pmdctl
                reads it; if it is missing or unreadable the client has no
                token (GetInfo works, the rest is UNAUTHENTICATED) unless
                role was given, which then raises
    role        "viewer", "operator", "engineer" or "admin"
    timeout     the deadline of unary calls, seconds (SPEC.md: 10 s)
    tls_cert    TLS (docs/api.md "TLS"): a PEM file whose certificate alone
                is trusted, the tool's <state-dir>/tls/cert.pem copied from it
    tls_fingerprint  or instead the SHA-256 of the tool's certificate as
                pmdd logs it ("SHA256:AB:CD:..."), checked before the channel
                is made (pmd/tls.py)
    tls_server_name  the name the certificate must carry: "pmdd", what
                pmdd's own certificate carries; a site's, its host name
    credentials grpc.ChannelCredentials of the caller's own for a TLS listener
    options     extra grpc channel options
    channel     an existing grpc.Channel instead of target (tests, proxies)

    Tool calls are methods of the client (info, status, events); the other
    services are its attributes: recipes, measurements, calibration, config.
    A Client (its channel) may be shared by threads; a Stream belongs to the
    thread that iterates it, though any thread may cancel() it.
    """

    def __init__(self, target=DEFAULT_TARGET, token=None, token_file=None, role=None, timeout=DEFAULT_TIMEOUT,
                 *, tls_cert=None, tls_fingerprint=None, tls_server_name=tls.DEFAULT_SERVER_NAME, credentials=None,
                 options=None, channel=None):
        self._token_note = None
        if token is not None:  # "" : explicitly none
            self.token = token or None
            self.role = role_name(role) if role is not None else None
        elif token_file is not None:
            self.role, self.token = read_token_file(token_file, role)
        elif channel is None and (sock := socket_path(target)) is not None:
            # As pmdctl and the C++ client do: pmdd keeps its tokens file
            # beside its socket (<state-dir>/tokens). A file that is missing
            # or unreadable there leaves the client without a token (GetInfo
            # still works), unless a role was asked for.
            beside = os.path.join(os.path.dirname(sock), "tokens")
            try:
                self.role, self.token = read_token_file(beside, role)
            except PmdError as e:
                if role is not None:
                    raise
                self.token, self.role = None, None
                self._token_note = f"no token: {e.detail.reason if e.detail else e}"
        else:
            self.token, self.role = None, None
        self.target = target
        self.timeout = timeout
        self._own_channel = channel is None
        if channel is None:
            opts = list(options or [])
            if tls_cert is not None or tls_fingerprint is not None:
                credentials, tls_opts = tls.channel_credentials(target, tls_cert, tls_fingerprint, tls_server_name)
                opts += tls_opts
            channel = (grpc.secure_channel(target, credentials, opts) if credentials is not None
                       else grpc.insecure_channel(target, opts))
        self.channel = channel
        self._tool = tool_pb2_grpc.ToolStub(channel)
        self.recipes = Recipes(self, recipes_pb2_grpc.RecipesStub(channel))
        self.measurements = Measurements(self, measurements_pb2_grpc.MeasurementsStub(channel))
        self.calibration = Calibration(self, calibration_pb2_grpc.CalibrationStub(channel))
        self.config = Config(self, config_pb2_grpc.ConfigStub(channel))

    # -- plumbing ----------------------------------------------------------

    def metadata(self):
        """The call metadata: the authorization header when there is a token."""
        return (("authorization", "Bearer " + self.token),) if self.token else ()

    def _unary(self, method, request, timeout=None):
        try:
            return method(request, timeout=self.timeout if timeout is None else timeout, metadata=self.metadata())
        except grpc.RpcError as e:
            err = PmdError.from_rpc_error(e)
            if err.code == grpc.StatusCode.UNAUTHENTICATED and self._token_note:
                err.message += f" ({self._token_note})"
            raise err from e

    def _stream(self, method, request, timeout=None):
        return Stream(method(request, timeout=timeout, metadata=self.metadata()))

    def close(self):
        if self._own_channel:
            self.channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def wait_ready(self, timeout=10.0):
        """Wait until the daemon answers GetInfo (it is starting, the socket
        is not there yet ...); returns the GetInfoResponse."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.info(timeout=max(0.1, min(2.0, deadline - time.monotonic())))
            except PmdError as e:
                if not e.is_transport and e.code != grpc.StatusCode.DEADLINE_EXCEEDED:
                    raise
                if time.monotonic() >= deadline:
                    raise
            time.sleep(0.1)

    # -- Tool --------------------------------------------------------------

    def info(self, timeout=None):
        """Tool.GetInfo (no token needed): versions, api_major/minor,
        capabilities, limits, tool id, simulated, backends."""
        return self._unary(self._tool.GetInfo, tool_pb2.GetInfoRequest(), timeout)

    def status(self):
        """Tool.GetStatus: state, last error, current measurement, progress."""
        return self._unary(self._tool.GetStatus, tool_pb2.GetStatusRequest())

    def events(self, types=None):
        """Tool.WatchEvents as a Stream of pmd.v1.Event, from now on (the
        first is a STATE event). `types`: names ("state", "progress",
        "warning", "result") or numbers; None: all. Ends when cancelled."""
        request = tool_pb2.WatchEventsRequest(types=[_enum(t, _EVENT_TYPES, "types") for t in (types or ())])
        return self._stream(self._tool.WatchEvents, request)

    def capabilities(self):
        return set(self.info().capabilities)


class Recipes:
    """The Recipes service: recipes travel as JSON text (docs/recipes.md);
    put and validate also take a dict."""

    def __init__(self, client, stub):
        self._c = client
        self._stub = stub

    def list(self):
        """The latest version of each recipe, [pmd.v1.RecipeSummary]."""
        return list(self._c._unary(self._stub.List, recipes_pb2.ListRecipesRequest()).recipes)

    def get(self, name, version=None):
        """One version (the latest when None), a pmd.v1.RecipeVersion (.json)."""
        request = recipes_pb2.GetRecipeRequest(name=name)
        if version is not None:
            request.version = version
        return self._c._unary(self._stub.Get, request).recipe

    def get_json(self, name, version=None):
        """One version as a dict."""
        return json.loads(self.get(name, version).json)

    def put(self, recipe, expected_latest_version=None):
        """Stores a new version; PutRecipeResponse (name, version, created).
        A bad recipe raises PmdError INVALID_ARGUMENT 401 naming the field."""
        request = recipes_pb2.PutRecipeRequest(json=_json_text(recipe))
        if expected_latest_version is not None:
            request.expected_latest_version = expected_latest_version
        return self._c._unary(self._stub.Put, request)

    def validate(self, recipe):
        """Checks as put would; the verdict is in the ValidateRecipeResponse
        (valid, error: an ErrorDetail naming the field, normalized_json)."""
        return self._c._unary(self._stub.Validate, recipes_pb2.ValidateRecipeRequest(json=_json_text(recipe)))

    def delete(self, name):
        self._c._unary(self._stub.Delete, recipes_pb2.DeleteRecipeRequest(name=name))


class Measurements:
    """The Measurements service. Records are pmd.v1.Measurement messages
    (pmd.kind_name(m.kind), pmd.state_name(m.state) name their enums)."""

    def __init__(self, client, stub):
        self._c = client
        self._stub = stub

    # -- running a measurement --------------------------------------------

    def start(self, wafer_id, recipe=None, lot="", slot=0, kind=None, recipe_version=None, request_id="", study_of=()):
        """Measurements.Start: returns the `running` record as soon as the
        daemon accepted it. recipe None: the built-in recipe of a simulated
        wafer id; kind None: the recipe's ("single", "pre", "post").
        study_of: the ids of a repeatability study's earlier members
        (capability measurements.study); this measurement is its last and
        its result holds the study."""
        request = measurements_pb2.StartRequest(wafer_id=wafer_id, lot=lot, slot=slot,
                                                kind=_enum(kind, _KINDS, "kind"), recipe_name=recipe or "",
                                                request_id=request_id, study_of=list(study_of))
        if recipe_version is not None:
            request.recipe_version = recipe_version
        return self._c._unary(self._stub.Start, request).measurement

    def reprocess(self, id, recipe=None, recipe_version=None):
        """Measurements.Reprocess: processes stored measurement `id`'s raw
        frames again (its recipe kept them) into a new measurement; returns
        its `running` record (reprocessed_from_id = id). recipe None: the
        one it ran with; recipe_version None: the latest."""
        request = measurements_pb2.ReprocessRequest(id=id, recipe_name=recipe or "")
        if recipe_version is not None:
            request.recipe_version = recipe_version
        return self._c._unary(self._stub.Reprocess, request).measurement

    def watch(self, id):
        """Measurements.Watch: a Stream of pmd.v1.MeasurementProgress, the last
        with `ended` and the final record."""
        return self._c._stream(self._stub.Watch, measurements_pb2.WatchMeasurementRequest(id=id))

    def wait(self, id, timeout=None):
        """The final record of measurement `id` once it ended (done, failed
        or aborted; check .state). Follows Watch, and watches again after a
        lost connection. PmdError DEADLINE_EXCEEDED (local) after `timeout`
        seconds (None: no limit)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                break
            call = self._stub.Watch(measurements_pb2.WatchMeasurementRequest(id=id), timeout=left,
                                    metadata=self._c.metadata())
            try:
                for progress in call:
                    if progress.ended:
                        return progress.measurement
            except grpc.RpcError as e:
                err = PmdError.from_rpc_error(e)
                if err.code == grpc.StatusCode.DEADLINE_EXCEEDED:
                    break
                if not err.is_transport:
                    raise err from e
                time.sleep(0.2)
            finally:
                call.cancel()
        raise PmdError.local_error(grpc.StatusCode.DEADLINE_EXCEEDED, "id",
                                   f"measurement {id} had not ended after {timeout} s")

    def measure(self, wafer_id, recipe=None, lot="", slot=0, kind=None, recipe_version=None, timeout=None):
        """start() then wait(): the final record."""
        m = self.start(wafer_id, recipe, lot, slot, kind, recipe_version)
        return self.wait(m.id, timeout)

    def abort(self, id=0):
        """Aborts the running measurement (only `id`'s when set);
        AbortResponse (was_running, id). Idempotent."""
        return self._c._unary(self._stub.Abort, measurements_pb2.AbortRequest(id=id))

    def reset_error(self):
        """ERROR -> READY; returns the tool's state (a pmd.v1.ToolState number)."""
        return self._c._unary(self._stub.ResetError, measurements_pb2.ResetErrorRequest()).state

    def reprocess(self, id, recipe=None, recipe_version=None, request_id=""):
        """A new measurement from `id`'s raw frames with another recipe; its running record."""
        request = measurements_pb2.ReprocessRequest(id=id, recipe_name=recipe or "", request_id=request_id)
        if recipe_version is not None:
            request.recipe_version = recipe_version
        return self._c._unary(self._stub.Reprocess, request).measurement

    # -- the stored results -----------------------------------------------

    def get(self, id):
        return self._c._unary(self._stub.Get, measurements_pb2.GetMeasurementRequest(id=id)).measurement

    @staticmethod
    def _filter(wafer_id=None, lot=None, state=None, kind=None, recipe_name=None, started_from_unix_ms=None,
                started_to_unix_ms=None):
        f = measurements_pb2.MeasurementFilter(state=_enum(state, _STATES, "filter.state"),
                                               kind=_enum(kind, _KINDS, "filter.kind"))
        for field, value in (("wafer_id", wafer_id), ("lot", lot), ("recipe_name", recipe_name),
                             ("started_from_unix_ms", started_from_unix_ms),
                             ("started_to_unix_ms", started_to_unix_ms)):
            if value is not None:
                setattr(f, field, value)
        return f

    def list_page(self, page_token="", page_size=0, **filter):
        """One page: ([pmd.v1.Measurement], next_page_token ("" on the last))."""
        request = measurements_pb2.ListMeasurementsRequest(
            filter=self._filter(**filter), page=common_pb2.PageRequest(page_size=page_size, page_token=page_token))
        response = self._c._unary(self._stub.List, request)
        return list(response.measurements), response.next_page_token

    def list(self, wafer_id=None, lot=None, state=None, kind=None, recipe_name=None, started_from_unix_ms=None,
             started_to_unix_ms=None, limit=None, page_size=0):
        """Every record matching the filter (all set fields must match),
        newest first, following the pages; at most `limit` when set."""
        filter = dict(wafer_id=wafer_id, lot=lot, state=state, kind=kind, recipe_name=recipe_name,
                      started_from_unix_ms=started_from_unix_ms, started_to_unix_ms=started_to_unix_ms)
        out, token = [], ""
        while True:
            page, token = self.list_page(token, page_size, **filter)
            out.extend(page)
            if not token or (limit is not None and len(out) >= limit):
                return out if limit is None else out[:limit]

    def summary(self, id):
        """GetSummary as a dict:
            measurement   the record
            summary       summary.json parsed (None while running)
            summary_json  its text as stored
            maps          {name: {"name", "unit", "grid" (pmd.Grid), "tiff_bytes", "tiff_crc32c"}}
                          in the daemon's order
            frames        [{"name", "bytes"}] in FetchFrames' order
        """
        r = self._c._unary(self._stub.GetSummary, measurements_pb2.GetSummaryRequest(id=id))
        return {
            "measurement": r.measurement,
            "summary": json.loads(r.summary_json) if r.summary_json else None,
            "summary_json": r.summary_json,
            "maps": {m.name: {"name": m.name, "unit": m.unit, "grid": Grid.from_proto(m.grid),
                              "tiff_bytes": m.tiff_bytes, "tiff_crc32c": m.tiff_crc32c} for m in r.maps},
            "frames": [{"name": f.name, "bytes": f.bytes} for f in r.frames],
        }

    def fetch_map_bytes(self, id, name, encoding="tiff", have=b"", chunk_bytes=0, timeout=DEFAULT_FETCH_TIMEOUT,
                        retries=DEFAULT_FETCH_RETRIES):
        """FetchMap's bytes, checked: a FetchedObject (data, crc32c, grid, unit).

        `have`: bytes of this object already held (from an earlier,
        interrupted fetch): the fetch asks from len(have) on and checks the
        whole object's CRC32C over have + the rest. Each chunk's CRC32C is
        checked as it arrives; a lost stream (UNAVAILABLE without a fault, or
        a stream's deadline of `timeout` s), a chunk with a bad CRC or out of
        place, is resumed from the last good byte, up to `retries` times in
        a row without progress."""
        what = f"measurement {id} map {name}"
        enc = _enum(encoding, _ENCODINGS, "encoding")
        asm = _Assembler(what, have)
        grid, unit, streams, failures = None, "", 0, 0
        while True:
            request = measurements_pb2.FetchMapRequest(id=id, map=name, encoding=enc, offset=len(asm.data),
                                                       chunk_bytes=chunk_bytes)
            streams += 1
            start_len = len(asm.data)
            problem = None
            call = self._stub.FetchMap(request, timeout=timeout, metadata=self._c.metadata())
            try:
                for response in call:
                    if grid is None and response.HasField("grid"):
                        grid, unit = Grid.from_proto(response.grid), response.unit
                    if not asm.add(response.chunk):
                        problem = PmdError.local_error(grpc.StatusCode.DATA_LOSS, what,
                                                       f"chunk at {response.chunk.offset} dropped (CRC32C or offset)"
                                                       f" after {len(asm.data)} good bytes")
                        break
                    if asm.complete:
                        break
            except grpc.RpcError as e:
                problem = PmdError.from_rpc_error(e)
                if not _resumable(problem):
                    raise problem from e
            finally:
                if hasattr(call, "cancel"):
                    call.cancel()
            if asm.complete:
                if grid is None:
                    raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, what, "no stream carried the grid")
                return FetchedObject(bytes(asm.data), asm.crc, grid, unit, streams)
            if problem is None:
                problem = PmdError.local_error(grpc.StatusCode.DATA_LOSS, what,
                                               f"the stream ended at {len(asm.data)} without its last chunk")
            failures = 0 if len(asm.data) > start_len else failures + 1
            if failures > retries:
                raise problem
            if problem.is_transport:
                time.sleep(min(0.1 * 2 ** failures, 2.0))

    def fetch_map(self, id, name, encoding="raw", chunk_bytes=0, timeout=DEFAULT_FETCH_TIMEOUT,
                  retries=DEFAULT_FETCH_RETRIES):
        """One map as a pmd.Map: float32 values shaped (ny, nx), row 0 the
        smallest y, with its grid and unit. encoding "raw" (the values,
        MAP_ENCODING_RAW_F32LE) or "tiff" (the stored file, decoded here)."""
        enc = _enum(encoding, _ENCODINGS, "encoding")
        got = self.fetch_map_bytes(id, name, enc, chunk_bytes=chunk_bytes, timeout=timeout, retries=retries)
        make = Map.from_tiff if enc == measurements_pb2.MAP_ENCODING_TIFF else Map.from_raw
        return make(got.data, got.grid, got.unit, name, id)

    def fetch_maps(self, id, names=None, encoding="raw"):
        """{name: pmd.Map} of every map of the result (or of `names`)."""
        names = list(self.summary(id)["maps"]) if names is None else names
        return {n: self.fetch_map(id, n, encoding) for n in names}

    def fetch_frames(self, id, frame_index=0, chunk_bytes=0, timeout=DEFAULT_FETCH_TIMEOUT,
                     retries=DEFAULT_FETCH_RETRIES):
        """The raw frames (16-bit PNG) from `frame_index` on, one Frame at a
        time, each checked (chunk and frame CRC32C) and resumed as
        fetch_map_bytes is. PmdError FAILED_PRECONDITION when the recipe kept none."""
        index, asm, name, failures = frame_index, None, "", 0
        while True:
            offset = len(asm.data) if asm is not None else 0
            request = measurements_pb2.FetchFramesRequest(id=id, frame_index=index, offset=offset,
                                                          chunk_bytes=chunk_bytes)
            progressed, problem, finished = False, None, False
            call = self._stub.FetchFrames(request, timeout=timeout, metadata=self._c.metadata())
            try:
                for response in call:
                    if response.frame_index != index or index >= response.frame_count:
                        problem = PmdError.local_error(grpc.StatusCode.DATA_LOSS, "frame_index",
                                                       f"frame {response.frame_index} while {index} was due")
                        break
                    if asm is None:
                        asm = _Assembler(f"measurement {id} frame {index}")
                    if response.name:
                        name = response.name
                    if not asm.add(response.chunk):
                        problem = PmdError.local_error(grpc.StatusCode.DATA_LOSS, f"frame {index}",
                                                       "chunk dropped (CRC32C or offset)")
                        break
                    progressed = True
                    if asm.complete:
                        yield Frame(index, name, bytes(asm.data))
                        index, asm, name = index + 1, None, ""
                        if index >= response.frame_count:
                            finished = True
                            break
            except grpc.RpcError as e:
                problem = PmdError.from_rpc_error(e)
                if not _resumable(problem):
                    raise problem from e
            finally:
                call.cancel()
            if finished:
                return
            if problem is None:
                # An OK end before the last frame's last chunk: resume too.
                problem = PmdError.local_error(grpc.StatusCode.DATA_LOSS, f"frame {index}",
                                               "the stream ended before the last frame was complete")
            failures = 0 if progressed else failures + 1
            if failures > retries:
                raise problem
            if problem.is_transport:
                time.sleep(min(0.1 * 2 ** failures, 2.0))


class Calibration:
    """The Calibration service (calibration files: docs/calibration.md)."""

    def __init__(self, client, stub):
        self._c = client
        self._stub = stub

    def list(self):
        return list(self._c._unary(self._stub.List, calibration_pb2.ListCalibrationsRequest()).calibrations)

    def upload(self, data, label="", activate=False, chunk_bytes=1 << 20, timeout=120.0):
        """Uploads a calibration file (bytes, or a path); UploadCalibrationResponse.
        All or nothing: a broken upload stores nothing and is sent again."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            with open(data, "rb") as f:
                data = f.read()
        data = bytes(data)
        total_crc = crc32c(data)

        def requests():
            yield calibration_pb2.UploadCalibrationRequest(header=calibration_pb2.UploadCalibrationHeader(
                label=label, total_size=len(data), crc32c=total_crc, activate=activate))
            for offset in range(0, len(data), chunk_bytes):
                piece = data[offset:offset + chunk_bytes]
                yield calibration_pb2.UploadCalibrationRequest(chunk=common_pb2.Chunk(
                    offset=offset, total_size=len(data), data=piece, crc32c=crc32c(piece), object_crc32c=total_crc,
                    last=offset + len(piece) == len(data)))

        return self._c._unary(self._stub.Upload, requests(), timeout)

    def activate(self, id):
        return self._c._unary(self._stub.Activate, calibration_pb2.ActivateCalibrationRequest(id=id)).calibration

    def verify(self, calibration_id="", timeout=900.0, **fields):
        """Measures the reference sphere (minutes): VerifyCalibrationResponse.
        fields: radius_mm, aperture_mm, nominal_z_mm, grid_mm, edge_exclusion_mm,
        max_radius_error_pct, max_pv_um, max_rms_um, recipe. When the call gives
        up (timeout), pmdd aborts the measurement."""
        request = calibration_pb2.VerifyCalibrationRequest(calibration_id=calibration_id, **fields)
        return self._c._unary(self._stub.Verify, request, timeout)

    def fit(self, view_ids, camera_json="", label="", stride_px=0, no_sag=False, timeout=300.0):
        """Fits the screen from the tool's capture-only views (measurement
        ids of mirror poses, at least 3) and stores the calibration, not
        active: FitCalibrationResponse (docs/calibration.md "On the tool").
        camera_json "": the active calibration's camera."""
        request = calibration_pb2.FitCalibrationRequest(view_ids=list(view_ids), camera_json=camera_json, label=label,
                                                        stride_px=stride_px, no_sag=no_sag)
        return self._c._unary(self._stub.Fit, request, timeout)

    def fit_camera(self, view_ids, cols=9, rows=6, square_mm=25.0, check_only=False, timeout=300.0):
        """Fits the camera's intrinsics from the tool's board views (capture-only
        measurement ids): FitCalibrationResponse, camera.json in camera_json;
        check_only: each view's board corners and coverage only."""
        request = calibration_pb2.FitCalibrationRequest(view_ids=list(view_ids), kind=calibration_pb2.FIT_KIND_CAMERA,
                                                        board_cols=cols, board_rows=rows, board_square_mm=square_mm,
                                                        check_only=check_only)
        return self._c._unary(self._stub.Fit, request, timeout)


class Config:
    """The Config service: the config file of docs/config.md as JSON text."""

    def __init__(self, client, stub):
        self._c = client
        self._stub = stub

    def get(self):
        """GetConfigResponse: json, effective_json, revision."""
        return self._c._unary(self._stub.Get, config_pb2.GetConfigRequest())

    def set(self, config, expected_revision="", validate_only=False):
        """SetConfigResponse: revision, applied (the keys in effect at once), restart_required."""
        request = config_pb2.SetConfigRequest(json=_json_text(config), expected_revision=expected_revision,
                                              validate_only=validate_only)
        return self._c._unary(self._stub.Set, request)

