# The measurement pipeline: composition of the metrology modules, shared by
# pmd-lab and pmdd. Pure computation.
add_library(pmd_pipeline STATIC measure.cpp quality.cpp dies.cpp)
target_include_directories(pmd_pipeline PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
target_link_libraries(pmd_pipeline PUBLIC pmd_fringe pmd_reconstruction pmd_analysis PRIVATE nlohmann_json::nlohmann_json)
pmd_warnings(pmd_pipeline)

# Result directories of a measurement and of a stress computation: the
# pipeline's results as files (float32 TIFF + summary.json), beside the
# pipeline whose types they write; the file formats come from dataset/.
add_library(pmd_results STATIC result_io.cpp stress.cpp study.cpp)
target_link_libraries(pmd_results PUBLIC pmd_dataset pmd_pipeline PRIVATE opencv_core)
pmd_warnings(pmd_results)

# The screen calibration from mirror-pose datasets (screen_fit.hpp): pmd-lab
# calibrate screen and the tool's Calibration.Fit run the same procedure.
add_library(pmd_screen_fit STATIC screen_fit.cpp)
target_link_libraries(pmd_screen_fit PUBLIC pmd_dataset pmd_calibration_io pmd_calibration)
pmd_warnings(pmd_screen_fit)
