pmd_add_bench(bench_plc bench_plc.cpp)
target_link_libraries(bench_plc PRIVATE pmd_controller PkgConfig::PLC_MODBUS)
