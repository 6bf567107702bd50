# protocol/: the CRC32C, the messages (every type round-trips; every RPC has
# its role; SPEC.md's tables agree with the code and with docs/errors.md),
# a real gRPC server and client over a Unix socket, and the Python modules.
pmd_add_test(test_protocol test_crc32c.cpp test_messages.cpp test_grpc.cpp)
target_link_libraries(test_protocol PRIVATE pmd_protocol)
target_compile_definitions(test_protocol PRIVATE PMD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Debian's own interpreter, by path: python3-grpcio and python3-protobuf are
# installed for it, while the python3 first on PATH may be another (pyenv)
# without them. The modules must be generated first: the target
# pmd_protocol_python (in ALL).
add_test(NAME protocol_python
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_python_stubs.py)
set_tests_properties(protocol_python PROPERTIES
  ENVIRONMENT "PYTHONPATH=${PMD_PROTOCOL_PYTHON_DIR};PYTHONDONTWRITEBYTECODE=1"
  TIMEOUT 120)
