# The base every room may use: the error type of every module boundary
# (Status, Expected, Error). Nothing else, and no dependency.
add_library(pmd_base STATIC status.cpp)
target_include_directories(pmd_base PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
pmd_warnings(pmd_base)
