# Pure computation: no I/O, no threads of its own, no globals. Builds with
# Eigen, OpenCV core/calib3d, Ceres and SuiteSparse only.
add_library(pmd_metrology STATIC)
target_include_directories(pmd_metrology PUBLIC ${PROJECT_SOURCE_DIR}/firmware)
target_link_libraries(pmd_metrology PUBLIC Eigen3::Eigen opencv_core opencv_calib3d pmd_cholmod)
pmd_warnings(pmd_metrology)

foreach(part core geometry fringe integration reconstruction analysis calibration)
  add_subdirectory(${part})
endforeach()
