# The controller (issue 10): recipes, the fault table, the event bus, the
# simulated wafers and the capture sequencer in pmd_controller_core; the
# Controller itself, which needs the store, in pmd_controller.
add_library(pmd_controller_core STATIC recipe.cpp faults.cpp events.cpp sim_wafer.cpp sequencer.cpp)
target_include_directories(pmd_controller_core PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
target_link_libraries(pmd_controller_core PUBLIC pmd_hal pmd_hal_sim pmd_sim pmd_analysis pmd_json)
pmd_warnings(pmd_controller_core)
