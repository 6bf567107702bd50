pmd_add_test(test_hal test_frame.cpp test_registry.cpp test_sim.cpp test_modbus.cpp)
target_link_libraries(test_hal PRIVATE pmd_hal pmd_hal_sim pmd_sim)
target_include_directories(test_hal PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/sim)
# Debian's python3 (/usr/bin), whose python3-pymodbus the bootstrap installs;
# a python3 earlier on PATH (pyenv, a venv) would not have it.
set(PMD_SYSTEM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 that has Debian's python3-* test packages")
target_compile_definitions(test_hal PRIVATE PMD_SYSTEM_PYTHON="${PMD_SYSTEM_PYTHON}"
                           PMD_MODBUS_SERVER="${CMAKE_CURRENT_SOURCE_DIR}/modbus_io_server.py")
