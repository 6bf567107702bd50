# JSON field helpers (typed reads whose errors name the key path) and the
# camera/screen model JSON: shared by every reader of our formats, the
# simulator's scene files among them, so sim does not depend on dataset/.
add_library(pmd_json STATIC json_fields.cpp model_json.cpp)
target_include_directories(pmd_json PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/pmd>)
target_link_libraries(pmd_json PUBLIC pmd_core nlohmann_json::nlohmann_json Eigen3::Eigen)
pmd_warnings(pmd_json)
