# The target rig's own check: boots the VM and, in the guest, checks bochs-drm,
# the gpio-sim chip (16 named lines, pulls and values both ways) and the
# screendump handshake. No C++ code; pmd_add_target_test() is in
# cmake/target_rig.cmake.
pmd_add_target_test(NAME target_rig_smoke
                    COMMAND /bin/sh ${CMAKE_CURRENT_SOURCE_DIR}/smoke.sh
                    TIMEOUT 180)

# The rig from a C++ test binary: screendump handshake (target_rig.hpp) on a
# KMS dumb buffer, libgpiod on the gpio-sim chip.
find_package(PkgConfig REQUIRED)
pkg_check_modules(TARGET_RIG_DRM REQUIRED IMPORTED_TARGET libdrm)
pkg_check_modules(TARGET_RIG_GPIOD REQUIRED IMPORTED_TARGET libgpiod)
add_executable(test_target_rig test_target_rig.cpp)
target_link_libraries(test_target_rig PRIVATE GTest::gtest_main PkgConfig::TARGET_RIG_DRM
                      PkgConfig::TARGET_RIG_GPIOD)
pmd_warnings(test_target_rig)
pmd_add_target_test(NAME target_rig_cpp COMMAND $<TARGET_FILE:test_target_rig> TIMEOUT 180)
