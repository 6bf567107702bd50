# The controller: recipes, the fault table, the event bus, the state table
# and the capture sequencer in pmd_controller_core; the Controller itself
# (admission, a job's processing, calibrations, the daemon's config), which
# needs the store, in pmd_controller.
add_library(pmd_controller_core STATIC recipe.cpp faults.cpp events.cpp tool_state.cpp sequencer.cpp decode_feed.cpp)
target_include_directories(pmd_controller_core PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
target_link_libraries(pmd_controller_core PUBLIC pmd_hal pmd_analysis pmd_pipeline pmd_json pmd_store)
pmd_warnings(pmd_controller_core)

# pmd_store: the durable result store, recipe versions and measurement
# results on disk with an SQLite index, and the records' enums.
find_package(SQLite3 REQUIRED)
add_library(pmd_store STATIC store.cpp store_recipes.cpp store_measurements.cpp store_request_ids.cpp record_enums.cpp)
target_include_directories(pmd_store PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
# pmd_dataset: write_directory_atomic and the other durable writes;
# pmd_json: read_text and the JSON parser with its bounds.
target_link_libraries(pmd_store PUBLIC pmd_core PRIVATE pmd_dataset pmd_json SQLite::SQLite3)
pmd_warnings(pmd_store)
# pmd_allocator: pmdd's memory policy (allocator.hpp), on its own so the
# benchmarks that time what pmdd runs use it without the controller.
add_library(pmd_allocator STATIC allocator.cpp held_blocks.cpp)
target_include_directories(pmd_allocator PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
pmd_warnings(pmd_allocator)

# The Controller (needs the store, pmd_store) and the PLC's Modbus TCP server.
find_package(PkgConfig REQUIRED)
pkg_check_modules(PLC_MODBUS REQUIRED IMPORTED_TARGET GLOBAL libmodbus)
add_library(pmd_controller STATIC controller.cpp controller_state.cpp admission.cpp job.cpp daemon_config.cpp daemon_log.cpp process_job.cpp processing.cpp calibrations.cpp calibration_fit.cpp plc_server.cpp)
target_link_libraries(pmd_controller PUBLIC pmd_allocator pmd_controller_core pmd_store pmd_pipeline pmd_results pmd_dataset pmd_screen_fit pmd_plc_map spdlog::spdlog
                      PRIVATE pmd_protocol pmd_version PkgConfig::PLC_MODBUS PkgConfig::LIBSYSTEMD)  # pmd_version: calibration_fit.cpp
pmd_warnings(pmd_controller)
