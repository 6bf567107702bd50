# tests/python: the Python SDK (sdk/python) under pytest, by Debian's own
# interpreter (python3-grpcio, python3-protobuf, python3-numpy,
# python3-pytest; the python3 first on PATH may be another, e.g. pyenv's).
#   sdk_python          test_offline.py (no daemon: CRC32C, the error model,
#                       tokens, maps, TIFF, the client against a fake server
#                       that breaks streams) and test_sdk.py (a real pmdd on
#                       simulated hardware, started by the test itself),
#                       test_admin.py (Calibration and Config, on a pmdd of
#                       its own).
#                       Fails, never skips, when pmdd is missing.
#   sdk_python_tls      test_tls.py: the client over TLS (pinned by the
#                       certificate file and by its fingerprint).
#   sdk_python_package  the staged package (target pmd_sdk_python) imports
#                       on its own, pmd.v1 inside it.
set(PMD_SYSTEM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 that has Debian's python3-* test packages")

add_test(NAME sdk_python
         COMMAND ${PMD_SYSTEM_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}
                 --ignore=${CMAKE_CURRENT_SOURCE_DIR}/test_crash.py --ignore=${CMAKE_CURRENT_SOURCE_DIR}/test_tls.py)
# The source tree's package and the generated modules: what a developer uses.
set_tests_properties(sdk_python PROPERTIES
  ENVIRONMENT "PMD_PMDD=$<TARGET_FILE:pmdd>;PYTHONPATH=${PROJECT_SOURCE_DIR}/sdk/python:${PMD_PROTOCOL_PYTHON_DIR};PYTHONDONTWRITEBYTECODE=1"
  # Two measurements (~10-20 s each on an idle machine) and every map
  # fetched in both encodings; a shared CI machine is slower.
  TIMEOUT 1200 COST 200)

# pmdd killed with SIGKILL twenty times mid-measurement, on its
# own so that CTest runs it beside the others.
add_test(NAME pmdd_kill9
         COMMAND ${PMD_SYSTEM_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_crash.py)
set_tests_properties(pmdd_kill9 PROPERTIES
  ENVIRONMENT "PMD_PMDD=$<TARGET_FILE:pmdd>;PYTHONPATH=${PROJECT_SOURCE_DIR}/sdk/python:${PMD_PROTOCOL_PYTHON_DIR};PYTHONDONTWRITEBYTECODE=1"
  TIMEOUT 1200 COST 500)  # started early, beside the rest (tests/fuzz: COST)

# TLS on pmdd's TCP listener (docs/api.md "TLS"), on its own: seconds, not
# the minutes of sdk_python's measurements.
add_test(NAME sdk_python_tls
         COMMAND ${PMD_SYSTEM_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_tls.py)
set_tests_properties(sdk_python_tls PROPERTIES
  ENVIRONMENT "PMD_PMDD=$<TARGET_FILE:pmdd>;PYTHONPATH=${PROJECT_SOURCE_DIR}/sdk/python:${PMD_PROTOCOL_PYTHON_DIR};PYTHONDONTWRITEBYTECODE=1"
  TIMEOUT 120)

add_test(NAME sdk_python_package
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_package.py ${PMD_SDK_PYTHON_DIR})
set_tests_properties(sdk_python_package PROPERTIES ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1" TIMEOUT 60)

# pmdd under systemd's notify protocol, with the test as the service
# manager (docs/packaging.md "The unit"): READY, WATCHDOG, STOPPING, SIGTERM
# during a capture and during the processing.
add_test(NAME pmdd_systemd
         COMMAND ${PMD_SYSTEM_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/test_systemd.py)
set_tests_properties(pmdd_systemd PROPERTIES
  ENVIRONMENT "PMD_PMDD=$<TARGET_FILE:pmdd>;PYTHONPATH=${PROJECT_SOURCE_DIR}/sdk/python:${PMD_PROTOCOL_PYTHON_DIR};PYTHONDONTWRITEBYTECODE=1"
  TIMEOUT 900 COST 120)

# The wheel (target pmd_sdk_python_wheel) installed into virtual environments
# with no network, and pmd.Client finding the tokens beside pmdd's socket.
add_test(NAME sdk_python_wheel
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_wheel.py ${PMD_SDK_WHEEL} $<TARGET_FILE:pmdd>)
set_tests_properties(sdk_python_wheel PROPERTIES ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1" TIMEOUT 300)
