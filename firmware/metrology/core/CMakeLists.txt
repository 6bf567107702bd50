target_sources(pmd_metrology PRIVATE status.cpp)
