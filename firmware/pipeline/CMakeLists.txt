# The measurement pipeline: composition of the metrology modules, shared by
# pmd-lab and pmdd. Pure computation.
add_library(pmd_pipeline STATIC measure.cpp)
target_include_directories(pmd_pipeline PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
target_link_libraries(pmd_pipeline PUBLIC pmd_fringe pmd_reconstruction pmd_analysis)
pmd_warnings(pmd_pipeline)
