# The controller (issue 10). pmd_store: the durable result store, recipe
# versions and measurement results on disk with an SQLite index.
find_package(SQLite3 REQUIRED)
add_library(pmd_store STATIC store.cpp)
target_include_directories(pmd_store PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
# pmd_dataset: write_directory_atomic and the other durable writes;
# pmd_json: read_text and the JSON parser with its bounds.
target_link_libraries(pmd_store PUBLIC pmd_core PRIVATE pmd_dataset pmd_json SQLite::SQLite3)
pmd_warnings(pmd_store)
