# The base every room may use: the error type of every module boundary
# (Status, Expected, Error). Nothing else, and no dependency.
add_library(pmd_base STATIC status.cpp)
target_include_directories(pmd_base PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
pmd_warnings(pmd_base)

# pmd_version: version() and build_revision(), generated at every build from
# the project version and the checkout's git revision (cmake/write_version.cmake).
# Its own library, so a new commit relinks only the programs that say it.
set(PMD_BUILD_REVISION "" CACHE STRING "build revision to report instead of the git checkout's (for packagers)")
set(PMD_VERSION_CPP ${CMAKE_CURRENT_BINARY_DIR}/pmd_version.cpp)
add_custom_target(pmd_version_stamp
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DVERSION=${PROJECT_VERSION} -DREVISION=${PMD_BUILD_REVISION}
          -DOUT=${PMD_VERSION_CPP} -P ${PROJECT_SOURCE_DIR}/cmake/write_version.cmake
  BYPRODUCTS ${PMD_VERSION_CPP}
  COMMENT "pmd version ${PROJECT_VERSION}: the git revision"
  VERBATIM)
add_library(pmd_version STATIC version.cpp ${PMD_VERSION_CPP})
add_dependencies(pmd_version pmd_version_stamp)
target_include_directories(pmd_version PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
pmd_warnings(pmd_version)
