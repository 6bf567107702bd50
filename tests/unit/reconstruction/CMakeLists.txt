# RC and OC reconstruction: sampling of the decoded maps, RC slopes, the RC
# iteration and the OC comparison method, on ray-traced truth.
pmd_add_test(test_reconstruction test_sampling.cpp test_rc.cpp test_rc_kernels.cpp test_closed_form.cpp)
# OpenCV's undistortPoints gives the closed-form check its pixel rays.
target_link_libraries(test_reconstruction PRIVATE pmd_reconstruction pmd_sim opencv_core opencv_calib3d)
