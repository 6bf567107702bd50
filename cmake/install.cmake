# `cmake --install`: the libraries (static), their headers under
# include/pmd/ (included as "base/status.hpp", as in the tree),
# pmd-lab, and an exported package: find_package(pmd) gives pmd::<library>.
include(CMakePackageConfigHelpers)

set(PMD_INSTALLED_LIBRARIES
    pmd_base pmd_cholmod pmd_core pmd_json pmd_fringe pmd_integration pmd_reconstruction pmd_analysis pmd_calibration
    pmd_pipeline pmd_dataset pmd_calibration_io pmd_charuco pmd_results pmd_sim)

install(TARGETS ${PMD_INSTALLED_LIBRARIES} EXPORT pmdTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/pmd)
install(TARGETS pmd-lab RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
install(DIRECTORY firmware/base firmware/metrology firmware/json firmware/pipeline firmware/dataset firmware/sim
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/pmd COMPONENT dev
        FILES_MATCHING PATTERN "*.hpp")

set(PMD_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/pmd)
install(EXPORT pmdTargets NAMESPACE pmd:: DESTINATION ${PMD_CMAKE_DIR} COMPONENT dev)
configure_package_config_file(cmake/pmdConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/pmdConfig.cmake
                              INSTALL_DESTINATION ${PMD_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/pmdConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/pmdConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/pmdConfigVersion.cmake
        DESTINATION ${PMD_CMAKE_DIR} COMPONENT dev)
