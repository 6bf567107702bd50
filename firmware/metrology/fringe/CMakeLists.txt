pmd_metrology_module(pmd_fringe pattern.cpp)
target_link_libraries(pmd_fringe PUBLIC pmd_core)
