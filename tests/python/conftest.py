"""pytest setup for tests/python: the SDK from this source tree.

CTest (tests/python/CMakeLists.txt) sets PYTHONPATH to sdk/python and the
generated pmd.v1 modules; run by hand, this puts sdk/python first, and
PMD_PROTOCOL_PYTHON_DIR (or PYTHONPATH) must name ${build}/protocol/python.
"""

import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SDK = os.path.join(REPO, "sdk", "python")
if SDK not in sys.path:
    sys.path.insert(0, SDK)
