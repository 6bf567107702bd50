# The SDK: the C++ client pmd_sdk (include/pmd/client.hpp)
# over protocol/'s generated stubs, and the C API pmd_sdk_c
# (include/pmd/pmd.h), a shared library for C, C#, LabVIEW and ctypes.
# Installed with the protocol library and headers as the CMake package
# PmdSdk (find_package(PmdSdk): PmdSdk::pmd_sdk, PmdSdk::pmd_sdk_c) and the
# pkg-config files pmd-sdk (C++) and pmd-sdk-c (C).
add_library(pmd_sdk SHARED src/client.cpp src/files.cpp src/tls_pin.cpp)
target_include_directories(pmd_sdk PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                          $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(pmd_sdk PUBLIC pmd_protocol)
target_compile_definitions(pmd_sdk PRIVATE PMD_SDK_VERSION_STRING="${PROJECT_VERSION}")
set_target_properties(pmd_sdk PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
pmd_warnings(pmd_sdk)

# The C library, built on the C++ client: it exports pmd_* only, and
# shares libpmd_sdk and libpmd_protocol with whatever else the process
# loads, so that a program (or two plug-ins) may use both SDKs.
add_library(pmd_sdk_c SHARED src/c_api.cpp)
target_include_directories(pmd_sdk_c PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                            $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(pmd_sdk_c PRIVATE pmd_sdk)
target_compile_definitions(pmd_sdk_c PRIVATE PMD_SDK_C_BUILD)
target_link_options(pmd_sdk_c PRIVATE -Wl,--exclude-libs,ALL -Wl,--no-undefined)
set_target_properties(pmd_sdk_c PROPERTIES C_VISIBILITY_PRESET hidden CXX_VISIBILITY_PRESET hidden
                      VISIBILITY_INLINES_HIDDEN ON VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
pmd_warnings(pmd_sdk_c)

# --- install: libraries, headers, the CMake package, pkg-config files ---
# All in the component "sdk": `cmake --install <build> --component sdk`
# installs the SDK alone (what a host PC needs).
include(CMakePackageConfigHelpers)
set(PMD_SDK_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/PmdSdk)
install(TARGETS pmd_sdk pmd_sdk_c pmd_protocol EXPORT PmdSdkTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT sdk
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT sdk
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT sdk)
install(FILES include/pmd/client.hpp include/pmd/files.hpp include/pmd/pmd.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/pmd COMPONENT sdk)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/protocol/include/pmd/protocol DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/pmd COMPONENT sdk
        FILES_MATCHING PATTERN "*.hpp")
install(DIRECTORY ${PMD_PROTOCOL_CPP_DIR}/pmd/v1 DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/pmd COMPONENT sdk
        FILES_MATCHING PATTERN "*.h")
install(DIRECTORY ${PROJECT_SOURCE_DIR}/protocol/pmd/v1 DESTINATION ${CMAKE_INSTALL_DATADIR}/pmd/proto/pmd COMPONENT sdk
        FILES_MATCHING PATTERN "*.proto")
install(EXPORT PmdSdkTargets NAMESPACE PmdSdk:: DESTINATION ${PMD_SDK_CMAKE_DIR} COMPONENT sdk)
configure_package_config_file(cmake/PmdSdkConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/PmdSdkConfig.cmake
                              INSTALL_DESTINATION ${PMD_SDK_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/PmdSdkConfigVersion.cmake COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/PmdSdkConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/PmdSdkConfigVersion.cmake
        DESTINATION ${PMD_SDK_CMAKE_DIR} COMPONENT sdk)
# pkg-config files relative to their own place (${pcfiledir}), so that the
# prefix given to `cmake --install --prefix` is the one they name.
file(RELATIVE_PATH PMD_SDK_PC_TO_PREFIX /root/${CMAKE_INSTALL_LIBDIR}/pkgconfig /root)
foreach(pc pmd-sdk pmd-sdk-c)
  configure_file(cmake/${pc}.pc.in ${CMAKE_CURRENT_BINARY_DIR}/${pc}.pc @ONLY)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/${pc}.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig COMPONENT sdk)
endforeach()
install(DIRECTORY examples/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/sdk-examples COMPONENT sdk)

# The Python package (sdk/python): nothing to compile, a staged tree to install.
add_subdirectory(python)
