"""pmd: the Python client of the PMD wafer stress mapper's API (pmd.v1 over gRPC).

    import pmd
    tool = pmd.Client("unix:/var/lib/pmdd/pmdd.sock")  # the tokens file beside the socket
    print(tool.info().daemon_version)

The generated protobuf and gRPC modules are the subpackage pmd.v1
(`from pmd.v1 import tool_pb2`, as protoc writes their imports). They are
not in this source tree: CMake generates them (protocol/CMakeLists.txt,
target pmd_protocol_python) into ${build}/protocol/python/pmd/v1. This
package joins every `pmd` directory on sys.path (pkgutil.extend_path), so
with both sdk/python and ${build}/protocol/python on PYTHONPATH, pmd.v1 is
found there; an installed copy (target pmd_sdk_python, sdk/python/README.md)
has them inside. PMD_PROTOCOL_PYTHON_DIR in the environment names that
directory too.
"""

import os as _os
import pkgutil as _pkgutil

__path__ = _pkgutil.extend_path(__path__, __name__)
_extra = _os.environ.get("PMD_PROTOCOL_PYTHON_DIR")
if _extra and _os.path.isdir(_os.path.join(_extra, "pmd")) and _os.path.join(_extra, "pmd") not in __path__:
    __path__.append(_os.path.join(_extra, "pmd"))

try:
    from pmd.v1 import tool_pb2 as _tool_pb2  # noqa: F401
except ImportError as _e:  # pragma: no cover - the message is the point
    raise ImportError(
        "pmd: the generated pmd.v1 modules are missing: build the CMake target pmd_protocol_python and put "
        "${build}/protocol/python on PYTHONPATH (or set PMD_PROTOCOL_PYTHON_DIR to it); see sdk/python/README.md"
    ) from _e

from pmd.client import (DEFAULT_TARGET, DEFAULT_TIMEOUT, Calibration, Client, Config, FetchedObject,  # noqa: E402
                        Frame, Measurements, Recipes, Stream, kind_name, min_role, state_name, tool_state_name)
from pmd.crc32c import crc32c, crc32c_combine, crc32c_extend  # noqa: E402
from pmd.errors import PmdError, decode_status_details  # noqa: E402
from pmd.maps import Grid, Map  # noqa: E402
from pmd.tokens import ROLES, parse_tokens, read_token_file  # noqa: E402
from pmd.v1.measurements_pb2 import Measurement  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Calibration", "Client", "Config", "DEFAULT_TARGET", "DEFAULT_TIMEOUT", "FetchedObject", "Frame", "Grid",
    "Map", "Measurement", "Measurements", "PmdError", "ROLES", "Recipes", "Stream", "crc32c",
    "crc32c_combine", "crc32c_extend", "decode_status_details", "kind_name", "min_role", "parse_tokens",
    "read_token_file", "state_name", "tool_state_name",
]
