# Optical forward model: scene -> camera frames (docs/simulator.md). Used by
# the tests as ground truth and by the simulated HAL. Not metrology: it may
# use threads and OpenCV imgproc.
add_library(pmd_sim STATIC surface.cpp scene.cpp trace.cpp trace_cache.cpp render.cpp sensor.cpp plate.cpp mirror.cpp board.cpp)
target_include_directories(pmd_sim PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
target_link_libraries(pmd_sim PUBLIC pmd_core pmd_fringe pmd_json opencv_core opencv_imgproc Threads::Threads)
pmd_warnings(pmd_sim)
# The sensor's per-pixel loops vectorize at -O3 once sqrt need not set
# errno; no contraction, so the counts are those of scalar code (sensor.cpp).
set_source_files_properties(sensor.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-ffp-contract=off")
