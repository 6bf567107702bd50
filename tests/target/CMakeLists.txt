# The target rig's own checks (tests/target/README.md); pmd_add_target_test()
# is in cmake/target_rig.cmake.
#
# target_rig_smoke: a shell script, no C++ code. In the guest: bochs-drm, the
# gpio-sim chip (16 named lines, pulls and values both ways, edges) and the
# screendump handshake.
pmd_add_target_test(NAME target_rig_smoke
                    COMMAND /bin/sh ${CMAKE_CURRENT_SOURCE_DIR}/smoke.sh
                    TIMEOUT 180)

# target_rig_cpp: the rig from a C++ test binary: the screendump handshake
# (tests/common/target_rig.hpp) on a KMS dumb buffer, libgpiod on gpio-sim.
find_package(PkgConfig REQUIRED)
pkg_check_modules(TARGET_RIG_DRM REQUIRED IMPORTED_TARGET libdrm)
pkg_check_modules(TARGET_RIG_GPIOD REQUIRED IMPORTED_TARGET libgpiod)
add_executable(test_target_rig test_target_rig.cpp)
target_include_directories(test_target_rig PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)
target_link_libraries(test_target_rig PRIVATE GTest::gtest_main PkgConfig::TARGET_RIG_DRM
                      PkgConfig::TARGET_RIG_GPIOD)
pmd_warnings(test_target_rig)
pmd_add_target_test(NAME target_rig_cpp COMMAND $<TARGET_FILE:test_target_rig> TIMEOUT 180)

# The hal backends that need kernel drivers (tests/target/hal).
add_subdirectory(hal)
add_subdirectory(controller)
add_subdirectory(pmdd)
