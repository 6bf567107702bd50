# The plot library's pictures as files (durable writes through dataset/):
# pmd-lab's and the tests'.
add_library(pmd_plot_files STATIC plot_files.cpp)
target_link_libraries(pmd_plot_files PUBLIC pmd_plot PRIVATE pmd_dataset)
pmd_warnings(pmd_plot_files)

add_executable(pmd-lab main.cpp cmd_decode.cpp cmd_simulate.cpp cmd_process.cpp cmd_integrate.cpp cmd_stress.cpp
               cmd_calibrate.cpp cmd_verify.cpp process_dataset.cpp)
target_include_directories(pmd-lab PRIVATE ${PROJECT_SOURCE_DIR}/host_tools)
target_link_libraries(pmd-lab PRIVATE pmd_version pmd_calibration_io pmd_charuco pmd_results pmd_dataset pmd_fringe pmd_sim pmd_plot_files pmd_calibration pmd_pipeline pmd_screen_fit CLI11::CLI11)
pmd_warnings(pmd-lab)
