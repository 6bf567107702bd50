"""The generated pmd.v1 Python modules, run by Debian's /usr/bin/python3
with python3-protobuf and python3-grpcio (CTest protocol_python): every
module imports, a message builds and round-trips, the role option reads
from the descriptor, and a real grpc server and channel on a Unix socket
answer Tool.GetInfo and carry an ErrorDetail in grpc-status-details-bin,
as the Python SDK will read it (Debian 12 has no grpcio-status)."""

import concurrent.futures
import os
import sys
import tempfile

import grpc

from pmd.v1 import calibration_pb2, calibration_pb2_grpc  # noqa: F401
from pmd.v1 import common_pb2, config_pb2, config_pb2_grpc  # noqa: F401
from pmd.v1 import errors_pb2, measurements_pb2, measurements_pb2_grpc
from pmd.v1 import recipes_pb2, recipes_pb2_grpc  # noqa: F401
from pmd.v1 import tool_pb2, tool_pb2_grpc

failures = []


def check(condition, what):
    if not condition:
        failures.append(what)
        print("FAIL:", what, file=sys.stderr)


# A message builds and round-trips.
start = measurements_pb2.StartRequest(wafer_id="sim-300-200", lot="LOT-42", slot=25,
                                      kind=common_pb2.MEASUREMENT_KIND_POST, recipe_name="oxide-300",
                                      recipe_version=3)
back = measurements_pb2.StartRequest.FromString(start.SerializeToString())
check(back == start, "StartRequest round trip")
check(back.HasField("recipe_version") and back.recipe_version == 3, "optional recipe_version keeps presence")

# The role of each RPC, from the descriptor's custom option.
get_info = tool_pb2.DESCRIPTOR.services_by_name["Tool"].methods_by_name["GetInfo"]
check(get_info.GetOptions().Extensions[common_pb2.min_role] == common_pb2.ROLE_PUBLIC, "GetInfo is public")
start_m = measurements_pb2.DESCRIPTOR.services_by_name["Measurements"].methods_by_name["Start"]
check(start_m.GetOptions().Extensions[common_pb2.min_role] == common_pb2.ROLE_OPERATOR, "Start needs an operator")
for module in (tool_pb2, recipes_pb2, measurements_pb2, calibration_pb2, config_pb2):
    for service in module.DESCRIPTOR.services_by_name.values():
        for method in service.methods:
            role = method.GetOptions().Extensions[common_pb2.min_role]
            check(role != common_pb2.ROLE_UNSPECIFIED, f"{service.name}.{method.name} has a role")


class Tool(tool_pb2_grpc.ToolServicer):
    def GetInfo(self, request, context):
        return tool_pb2.GetInfoResponse(product="pmdd", api_major=1, api_minor=0,
                                        capabilities=["measurements.fetch_map"])

    def GetStatus(self, request, context):
        # The error model by hand: RpcStatus (= google.rpc.Status) holding
        # an ErrorDetail, in the trailer, then the status itself.
        detail = errors_pb2.ErrorDetail(code=405, name="busy", reason="measurement 7 is running")
        status = errors_pb2.RpcStatus(code=grpc.StatusCode.FAILED_PRECONDITION.value[0], message="405 busy")
        status.details.add().Pack(detail)
        context.set_trailing_metadata((("grpc-status-details-bin", status.SerializeToString()),))
        context.abort(grpc.StatusCode.FAILED_PRECONDITION, "405 busy")


with tempfile.TemporaryDirectory(prefix="pmd-protocol-py-") as tmp:
    address = "unix:" + os.path.join(tmp, "pmdd.sock")
    server = grpc.server(concurrent.futures.ThreadPoolExecutor(max_workers=2))
    tool_pb2_grpc.add_ToolServicer_to_server(Tool(), server)
    check(server.add_insecure_port(address) == 1, "bound " + address)
    server.start()
    try:
        with grpc.insecure_channel(address) as channel:
            stub = tool_pb2_grpc.ToolStub(channel)
            info = stub.GetInfo(tool_pb2.GetInfoRequest(), timeout=10)
            check(info.product == "pmdd" and info.api_major == 1, "GetInfo over the socket")
            try:
                stub.GetStatus(tool_pb2.GetStatusRequest(), timeout=10)
                check(False, "GetStatus should have failed")
            except grpc.RpcError as e:
                check(e.code() == grpc.StatusCode.FAILED_PRECONDITION, "status code FAILED_PRECONDITION")
                raw = dict(e.trailing_metadata() or ()).get("grpc-status-details-bin")
                check(raw is not None, "grpc-status-details-bin in the trailer")
                if raw is not None:
                    status = errors_pb2.RpcStatus.FromString(raw)
                    detail = errors_pb2.ErrorDetail()
                    check(len(status.details) == 1 and status.details[0].Unpack(detail), "one ErrorDetail")
                    check(detail.code == 405 and detail.name == "busy", "the detail's code and name")
    finally:
        server.stop(grace=None)

if failures:
    sys.exit(1)
print("pmd.v1 Python modules: ok")
