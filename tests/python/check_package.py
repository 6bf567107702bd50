"""CTest sdk_python_package: the staged package (CMake target pmd_sdk_python,
${build}/sdk/python) imports on its own, with pmd.v1 inside it, i.e. it is
the tree `pip install --no-build-isolation` would install."""

import os
import sys

staged = os.path.realpath(sys.argv[1])
sys.path[:] = [staged] + [p for p in sys.path if p and "sdk" not in p and "protocol" not in p]
os.environ.pop("PMD_PROTOCOL_PYTHON_DIR", None)

import pmd  # noqa: E402
from pmd.v1 import measurements_pb2, tool_pb2  # noqa: E402

for module in (pmd, tool_pb2, measurements_pb2):
    where = os.path.realpath(module.__file__)
    if not where.startswith(staged + os.sep):
        sys.exit(f"{module.__name__} came from {where}, not from {staged}")
for name in ("pyproject.toml", "README.md", os.path.join("pmd", "v1", "__init__.py")):
    if not os.path.isfile(os.path.join(staged, name)):
        sys.exit(f"{name} missing in {staged}")
assert pmd.crc32c(b"123456789") == 0xE3069283
print("staged pmd package: ok")
