pmd_add_test(test_hal test_frame.cpp test_registry.cpp test_sim.cpp test_modbus.cpp test_thread_priority.cpp test_starvation_guard.cpp)
target_link_libraries(test_hal PRIVATE pmd_hal pmd_hal_sim pmd_sim)
target_include_directories(test_hal PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/sim)
# Debian's python3 (/usr/bin), whose python3-pymodbus the bootstrap installs;
# a python3 earlier on PATH (pyenv, a venv) would not have it.
set(PMD_SYSTEM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 that has Debian's python3-* test packages")
target_compile_definitions(test_hal PRIVATE PMD_SYSTEM_PYTHON="${PMD_SYSTEM_PYTHON}"
                           PMD_MODBUS_SERVER="${CMAKE_CURRENT_SOURCE_DIR}/modbus_io_server.py")

# Aravis's fake cameras: the in-process one and arv-fake-gv-camera-0.8 on
# 127.0.0.1 (its GVCP port is fixed, so one test at a time holds it).
find_program(PMD_ARV_FAKE_GV_CAMERA arv-fake-gv-camera-0.8 REQUIRED)
pmd_add_test(test_hal_aravis test_aravis.cpp RESOURCE_LOCK gige_vision_gvcp_port)
target_link_libraries(test_hal_aravis PRIVATE pmd_hal)
target_compile_definitions(test_hal_aravis PRIVATE PMD_ARV_FAKE_GV_CAMERA="${PMD_ARV_FAKE_GV_CAMERA}")

# pmdd-hw-check on the simulated tool, and its one-line answer to a bad config.
add_test(NAME hw_check_sim COMMAND pmdd-hw-check --config ${CMAKE_CURRENT_SOURCE_DIR}/hw_sim.json --list --pattern 0.05 --fire 2 --inputs --set vacuum=1)
set_tests_properties(hw_check_sim PROPERTIES PASS_REGULAR_EXPRESSION "trigger 2 -> frame 1 .*input vacuum_ok: inactive.*output vacuum driven active.*safe state applied")
add_test(NAME hw_check_bad_backend COMMAND pmdd-hw-check --config ${CMAKE_CURRENT_SOURCE_DIR}/hw_bad.json --list)
set_tests_properties(hw_check_bad_backend PROPERTIES PASS_REGULAR_EXPRESSION "^pmdd-hw-check: hardware.camera.backend: unknown backend \"genicam-magic\" \\(known: aravis, sim\\)\n$")
