# Pure computation: no I/O, no threads of its own, no globals. Builds with
# Eigen, OpenCV core/calib3d, Ceres and SuiteSparse only. One static library
# per module so each builds and tests on its own.
function(pmd_metrology_module name)
  add_library(${name} STATIC ${ARGN})
  target_include_directories(${name} PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
  pmd_warnings(${name})
endfunction()

pmd_metrology_module(pmd_core core/isa.cpp core/mask.cpp geometry/camera.cpp geometry/screen.cpp)
target_link_libraries(pmd_core PUBLIC pmd_base Eigen3::Eigen)

foreach(part fringe integration reconstruction analysis calibration)
  add_subdirectory(${part})
endforeach()
# The erosion's byte loops vectorise at -O3 (RelWithDebInfo is -O2).
set_source_files_properties(core/mask.cpp PROPERTIES COMPILE_OPTIONS "-O3")
