# The SDK's examples, built out of tree against an installed SDK:
#   cmake -S <prefix>/share/doc/pmd/sdk-examples -B build -DCMAKE_PREFIX_PATH=<prefix>
cmake_minimum_required(VERSION 3.25)
project(pmd_sdk_examples LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(PmdSdk 0.1 REQUIRED)

# C++: pmd::Client (libpmd_sdk; gRPC and protobuf come with it).
add_executable(pmd_example_cpp cpp/measure.cpp)
target_link_libraries(pmd_example_cpp PRIVATE PmdSdk::pmd_sdk)

# C: pmd.h over the shared library libpmd_sdk_c.
add_executable(pmd_example_c c/measure.c)
target_link_libraries(pmd_example_c PRIVATE PmdSdk::pmd_sdk_c)
set_target_properties(pmd_example_c PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON)
