# pmdctl (docs/pmdctl.md): the daemon from a shell, on the SDK.
add_executable(pmdctl main.cpp)
target_include_directories(pmdctl PRIVATE ${PROJECT_SOURCE_DIR}/host_tools)
target_link_libraries(pmdctl PRIVATE pmd_sdk pmd_plot pmd_dataset CLI11::CLI11 nlohmann_json::nlohmann_json)
pmd_warnings(pmdctl)
install(TARGETS pmdctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
