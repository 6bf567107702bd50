# pmdd-hw-check: the hardware brought up backend by backend (docs/hardware.md).
add_executable(pmdd-hw-check hw_check.cpp)
target_link_libraries(pmdd-hw-check PRIVATE pmd_version pmd_hal pmd_dataset pmd_fringe CLI11::CLI11)
pmd_warnings(pmdd-hw-check)
