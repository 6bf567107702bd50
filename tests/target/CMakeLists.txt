# The target rig's own check: boots the VM and, in the guest, checks bochs-drm,
# the gpio-sim chip (16 named lines, pulls and values both ways) and the
# screendump handshake. No C++ code; pmd_add_target_test() is in
# cmake/target_rig.cmake.
pmd_add_target_test(NAME target_rig_smoke
                    COMMAND /bin/sh ${CMAKE_CURRENT_SOURCE_DIR}/smoke.sh
                    TIMEOUT 180)
