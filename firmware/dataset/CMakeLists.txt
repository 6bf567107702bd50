# Dataset, result and map I/O shared by pmd-lab and pmdd (not metrology:
# this is where files are read and written).
add_library(pmd_dataset STATIC json_fields.cpp model_json.cpp files.cpp paths.cpp images.cpp result.cpp dataset.cpp calibration_file.cpp)
target_include_directories(pmd_dataset PUBLIC ${PROJECT_SOURCE_DIR}/firmware)
target_link_libraries(pmd_dataset PUBLIC pmd_core pmd_fringe nlohmann_json::nlohmann_json
                      PRIVATE opencv_core opencv_imgcodecs)
# calibration_file.cpp: SHA-256 of calibration sources.
find_package(OpenSSL REQUIRED)
target_link_libraries(pmd_dataset PRIVATE OpenSSL::Crypto)
pmd_warnings(pmd_dataset)

# Result directories of measurements and stress (needs the pipeline types).
add_library(pmd_results STATIC result_io.cpp)
target_link_libraries(pmd_results PUBLIC pmd_dataset pmd_pipeline PRIVATE opencv_core)
pmd_warnings(pmd_results)
