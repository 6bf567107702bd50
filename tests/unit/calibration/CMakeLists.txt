pmd_add_test(test_calibration
  test_camera_intrinsics.cpp test_screen_calibration.cpp test_sag.cpp test_end_to_end.cpp test_calibration_file.cpp
  test_cli.cpp test_reference_sphere.cpp)
target_link_libraries(test_calibration PRIVATE pmd_calibration_io pmd_charuco pmd_calibration pmd_sim pmd_dataset pmd_pipeline pmd_plot_files)
# test_cli.cpp runs the pmd-lab binary on datasets it writes.
add_dependencies(test_calibration pmd-lab)
target_compile_definitions(test_calibration PRIVATE PMD_LAB_EXE="$<TARGET_FILE:pmd-lab>")

# Calibration accuracy on rendered data (its own binary:
# no pmd-lab to build, and its long cases stand apart in CTest).
pmd_add_test(test_calibration_accuracy test_calibration_accuracy.cpp)
target_link_libraries(test_calibration_accuracy PRIVATE pmd_calibration pmd_sim)

# ChArUco boards: detection (pmd_charuco, OpenCV's aruco) and intrinsics
# from partial views.
pmd_add_test(test_charuco test_charuco.cpp)
target_link_libraries(test_charuco PRIVATE pmd_charuco pmd_calibration pmd_sim)
