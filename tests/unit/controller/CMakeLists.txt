pmd_add_test(test_controller_core test_controller_core.cpp)
target_link_libraries(test_controller_core PRIVATE pmd_controller_core)
target_compile_definitions(test_controller_core PRIVATE PMD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The reuse of large blocks behind the global operator new (pmd_allocator).
pmd_add_test(test_held_blocks test_held_blocks.cpp)
target_link_libraries(test_held_blocks PRIVATE pmd_allocator Threads::Threads)

# The controller. test_store: the durable result store on a real
# SQLite file, with store_crash_helper for the kill -9 loop.
add_executable(store_crash_helper store_crash_helper.cpp)
target_link_libraries(store_crash_helper PRIVATE pmd_store pmd_dataset)
pmd_warnings(store_crash_helper)

find_package(SQLite3 REQUIRED)  # the test reads the index's pragmas itself
pmd_add_test(test_store test_store.cpp)
target_link_libraries(test_store PRIVATE pmd_store pmd_dataset SQLite::SQLite3 Threads::Threads)
add_dependencies(test_store store_crash_helper)
target_compile_definitions(test_store PRIVATE PMD_STORE_CRASH_HELPER="$<TARGET_FILE:store_crash_helper>")
# The Controller on the simulated tool, and the PLC server with real Modbus
# clients (mbpoll, pymodbus).
pmd_add_test(test_controller test_controller.cpp test_decode_feed.cpp test_sequencer_faults.cpp)
target_link_libraries(test_controller PRIVATE pmd_controller pmd_calibration)
pmd_add_test(test_controller_load test_controller_load.cpp RUN_SERIAL)
target_link_libraries(test_controller_load PRIVATE pmd_controller)
pmd_add_test(test_plc test_plc.cpp)
target_link_libraries(test_plc PRIVATE pmd_controller PkgConfig::PLC_MODBUS)
target_compile_definitions(test_plc PRIVATE PMD_SYSTEM_PYTHON="${PMD_SYSTEM_PYTHON}" PMD_PLC_CLIENT="${CMAKE_CURRENT_SOURCE_DIR}/plc_client.py"
                           PMD_PMDCTL="$<TARGET_FILE:pmdctl>")
add_dependencies(test_plc pmdctl)  # `pmdctl plc` against the server
