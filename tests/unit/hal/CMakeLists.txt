pmd_add_test(test_hal test_frame.cpp test_registry.cpp test_sim.cpp test_modbus.cpp)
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
