# pmdctl (docs/pmdctl.md): the daemon from a shell, on the SDK.
add_executable(pmdctl main.cpp common.cpp cmd_status.cpp cmd_recipe.cpp cmd_measure.cpp cmd_results.cpp cmd_calibrate.cpp cmd_plc.cpp cmd_config.cpp
                      plc_view.cpp)
target_include_directories(pmdctl PRIVATE ${PROJECT_SOURCE_DIR}/host_tools)
# plc_view.cpp: libmodbus, and the register map's one header (pmd/protocol/plc_registers.hpp, pmd_plc_map).
target_link_libraries(pmdctl PRIVATE pmd_version pmd_sdk pmd_plot pmd_plc_map CLI11::CLI11 nlohmann_json::nlohmann_json PkgConfig::PLC_MODBUS)
pmd_warnings(pmdctl)
install(TARGETS pmdctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
