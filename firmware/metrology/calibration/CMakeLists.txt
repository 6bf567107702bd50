# System calibration (paper section 3, Appendix A): camera intrinsics from a
# checkerboard (OpenCV), screen pose and mirror planes in closed form
# (Takahashi et al. 2012), the inverse ray-trace bundle adjustment (Ceres),
# screen sag from the residuals (eq. 6) and the stage frame. Pure
# computation: no file I/O (dataset/calibration_file.* reads and writes).
find_package(Ceres REQUIRED)
pmd_metrology_module(pmd_calibration
  mirror.cpp observations.cpp camera_intrinsics.cpp closed_form.cpp bundle.cpp sag.cpp stage.cpp
  screen_calibration.cpp joint.cpp)
target_link_libraries(pmd_calibration PUBLIC pmd_core pmd_fringe pmd_analysis
                      PRIVATE Ceres::ceres opencv_calib3d opencv_imgproc)
