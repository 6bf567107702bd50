# Shared host-side code: PNG pictures for people (heatmaps, profiles) from
# plain arrays, returned as bytes.
add_library(pmd_plot STATIC plot.cpp)
target_include_directories(pmd_plot PUBLIC ${PROJECT_SOURCE_DIR}/host_tools)
target_link_libraries(pmd_plot PUBLIC pmd_base PRIVATE opencv_core opencv_imgproc opencv_imgcodecs)
pmd_warnings(pmd_plot)
