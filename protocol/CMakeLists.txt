# The wire contract (SPEC.md): pmd/v1/*.proto compiled into
#  - pmd_protocol, a shared library of the C++ messages and gRPC stubs plus
#    the small helpers every side needs (CRC32C, the error model, the API
#    version and default limits); consumers include "pmd/v1/tool.pb.h",
#    "pmd/v1/tool.grpc.pb.h" and "pmd/protocol/crc32c.hpp";
#  - the Python modules (pmd/v1/*_pb2.py, *_pb2_grpc.py, *_pb2.pyi) in
#    ${PMD_PROTOCOL_PYTHON_DIR}, for the Python SDK and the tests.
# Debian 12: protobuf 3.21 (libprotobuf-dev, protobuf-compiler), gRPC 1.51
# (libgrpc++-dev, protobuf-compiler-grpc); scripts/bootstrap.sh installs them.

# The PLC register map (docs/plc-register-map.md) is a wire contract too:
# a header of its own (pmd/protocol/plc_registers.hpp), so that the
# daemon's PLC server and `pmdctl plc` share it without protobuf.
add_library(pmd_plc_map INTERFACE)
target_include_directories(pmd_plc_map INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)

find_package(Protobuf 3.21 REQUIRED)
find_package(PkgConfig REQUIRED)
# Debian's gRPC ships a CMake package too, but grpc++.pc is the interface
# it documents; GLOBAL so that the controller and the SDK can name it.
pkg_check_modules(GRPCPP REQUIRED IMPORTED_TARGET GLOBAL grpc++>=1.51)
find_program(PMD_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
find_program(PMD_GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)

set(PMD_PROTO_NAMES common errors tool recipes measurements calibration config)
set(proto_root ${CMAKE_CURRENT_SOURCE_DIR})
set(cpp_out ${CMAKE_CURRENT_BINARY_DIR}/cpp)
set(py_out ${CMAKE_CURRENT_BINARY_DIR}/python)
# For the SDK, pmdd and the tests: where the .proto files and the Python
# modules are.
set(PMD_PROTOCOL_PROTO_DIR ${proto_root} CACHE INTERNAL "root of pmd/v1/*.proto")
set(PMD_PROTOCOL_PYTHON_DIR ${py_out} CACHE INTERNAL "generated Python modules (import pmd.v1.tool_pb2)")
# The SDK installs the generated C++ headers from here.
set(PMD_PROTOCOL_CPP_DIR ${cpp_out} CACHE INTERNAL "generated C++ messages and stubs (pmd/v1/*.pb.h)")

set(protos)
set(cpp_outputs)
set(py_outputs)
foreach(name ${PMD_PROTO_NAMES})
  list(APPEND protos ${proto_root}/pmd/v1/${name}.proto)
  foreach(suffix .pb.h .pb.cc .grpc.pb.h .grpc.pb.cc)
    list(APPEND cpp_outputs ${cpp_out}/pmd/v1/${name}${suffix})
  endforeach()
  foreach(suffix _pb2.py _pb2.pyi _pb2_grpc.py)
    list(APPEND py_outputs ${py_out}/pmd/v1/${name}${suffix})
  endforeach()
endforeach()

# One protoc run per language over every file: the files import each other,
# and a run regenerates all of them when any changed. -I the protobuf
# include dir for google/protobuf/{any,descriptor}.proto.
add_custom_command(
  OUTPUT ${cpp_outputs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${cpp_out}
  COMMAND protobuf::protoc -I ${proto_root} -I ${Protobuf_INCLUDE_DIRS}
          --cpp_out=${cpp_out} --grpc_out=${cpp_out} --plugin=protoc-gen-grpc=${PMD_GRPC_CPP_PLUGIN} ${protos}
  DEPENDS ${protos} protobuf::protoc ${PMD_GRPC_CPP_PLUGIN}
  COMMENT "protoc: pmd/v1 C++ messages and gRPC stubs"
  VERBATIM)

# Python: protoc's own --python_out (its generated code matches Debian's
# python3-protobuf 3.21) and gRPC's grpc_python_plugin (matches
# python3-grpcio 1.51). Not python3-grpc-tools: Debian 12 has 1.14, whose
# bundled protoc is years older than the runtime.
add_custom_command(
  OUTPUT ${py_outputs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${py_out}
  COMMAND protobuf::protoc -I ${proto_root} -I ${Protobuf_INCLUDE_DIRS}
          --python_out=${py_out} --pyi_out=${py_out}
          --grpc_python_out=${py_out} --plugin=protoc-gen-grpc_python=${PMD_GRPC_PYTHON_PLUGIN} ${protos}
  DEPENDS ${protos} protobuf::protoc ${PMD_GRPC_PYTHON_PLUGIN}
  COMMENT "protoc: pmd/v1 Python modules and gRPC stubs"
  VERBATIM)
add_custom_target(pmd_protocol_python ALL DEPENDS ${py_outputs})
# The files themselves, for sdk/python's installable copy.
set(PMD_PROTOCOL_PYTHON_FILES ${py_outputs} CACHE INTERNAL "the generated pmd/v1/*.py(i) files")

# Shared: protobuf registers each .proto once per process, so a process
# that holds two copies of these descriptors (the C and the C++ SDK, or two
# plug-ins each with one) aborts at load. One library, linked by all.
add_library(pmd_protocol SHARED ${cpp_outputs} src/crc32c.cpp src/errors.cpp src/api.cpp)
set_target_properties(pmd_protocol PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
# SYSTEM: the generated headers are protoc's code, not ours; consumers
# compiled with pmd_warnings must not fail on them.
target_include_directories(pmd_protocol SYSTEM PUBLIC $<BUILD_INTERFACE:${cpp_out}>)
target_include_directories(pmd_protocol PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(pmd_protocol PUBLIC protobuf::libprotobuf PkgConfig::GRPCPP)
pmd_warnings(pmd_protocol)
# PIC: the SDK's C library (libpmd_sdk_c.so) links it in.
set_target_properties(pmd_protocol PROPERTIES POSITION_INDEPENDENT_CODE ON)
# ... and their sources are compiled without our warnings for the same
# reason (-w after pmd_warnings' flags silences them, -Werror included).
set_source_files_properties(${cpp_outputs} PROPERTIES COMPILE_OPTIONS -w)
