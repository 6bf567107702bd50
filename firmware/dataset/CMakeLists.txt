# Dataset, result and map I/O shared by pmd-lab and pmdd (not metrology:
# this is where files are read and written).
# PNG and TIFF through libpng and libtiff directly (codecs.cpp), not
# OpenCV's imgcodecs: a daemon has no use for the GDAL, GDCM and hundred
# other libraries that brings.
find_package(PNG REQUIRED)
find_package(TIFF REQUIRED)
add_library(pmd_dataset STATIC files.cpp paths.cpp codecs.cpp images.cpp result.cpp dataset.cpp calibration_file.cpp)
target_include_directories(pmd_dataset PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
target_link_libraries(pmd_dataset PUBLIC pmd_core pmd_json pmd_fringe nlohmann_json::nlohmann_json
                      PRIVATE PNG::PNG TIFF::TIFF)
# calibration_file.cpp: SHA-256 of calibration sources.
find_package(OpenSSL REQUIRED)
target_link_libraries(pmd_dataset PRIVATE OpenSSL::Crypto)
pmd_warnings(pmd_dataset)

# calibration.json assembled from a calibration run (pmd-lab, pmdd).
add_library(pmd_calibration_io STATIC calibration_assembly.cpp)
target_link_libraries(pmd_calibration_io PUBLIC pmd_dataset pmd_calibration)
pmd_warnings(pmd_calibration_io)

# ChArUco detection (OpenCV's aruco, a contrib module: kept out of
# metrology, which takes the corners it finds).
add_library(pmd_charuco STATIC charuco.cpp)
target_link_libraries(pmd_charuco PUBLIC pmd_calibration PRIVATE opencv_aruco opencv_imgproc opencv_core)
pmd_warnings(pmd_charuco)
