# The pmdd binary on the rig's real drivers (tests/target/pmdd/check_pmdd_rig.py):
# drm display, gpiod trigger and stage lines, and a simulated camera that
# renders what the real panel shows, driven by pmdctl and a pymodbus PLC.
pmd_add_target_test(NAME target_pmdd
                    COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_pmdd_rig.py
                            $<TARGET_FILE:pmdd> $<TARGET_FILE:pmdctl>
                            ${PROJECT_SOURCE_DIR}/tests/unit/controller/plc_client.py
                            ${PROJECT_SOURCE_DIR}/firmware/sim/scenes/wafer300_bow_bump.json ${PMD_IP}
                    TIMEOUT 900)
