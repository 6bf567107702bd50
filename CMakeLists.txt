cmake_minimum_required(VERSION 3.25)
project(pmd VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

include(GNUInstallDirs)
include(cmake/warnings.cmake)
# pmd.v1's generated code and the C++ client are shared libraries (one copy
# of the protobuf descriptors per process, however many of pmd's libraries
# it loads: docs/decisions.md "One protocol library"). Installed programs
# and libraries find them beside themselves, under any install prefix.
set(CMAKE_INSTALL_RPATH "$ORIGIN" "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
# Tests and benchmarks: on by default when pmd is the top-level project.
option(BUILD_TESTING "Build the tests and benchmarks" ${PROJECT_IS_TOP_LEVEL})

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs calib3d aruco)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)
# SuiteSparse 5 on Debian 12 ships neither a CMake config nor a .pc file.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSE_CONFIG_LIBRARY suitesparseconfig REQUIRED)
add_library(pmd_cholmod INTERFACE)
target_include_directories(pmd_cholmod SYSTEM INTERFACE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(pmd_cholmod INTERFACE ${CHOLMOD_LIBRARY} ${SUITESPARSE_CONFIG_LIBRARY})

# protocol/ first: the controller (pmdd's gRPC service) and the SDK build on it.
add_subdirectory(protocol)
add_subdirectory(firmware)
add_subdirectory(sdk)  # the client libraries on protocol/; pmdctl (host_tools) builds on the C++ one
add_subdirectory(host_tools)

if(BUILD_TESTING)
  enable_testing()
  find_package(GTest REQUIRED)
  find_package(benchmark REQUIRED)
  include(GoogleTest)
  add_subdirectory(tests)
endif()

include(cmake/install.cmake)
include(cmake/package.cmake)
