# Dependencies point one way: metrology <- sim <- hal <- controller.
# json/ (field helpers) serves dataset/ and sim/; dataset/ (file formats)
# sits beside sim: both build on metrology.
add_subdirectory(base)
add_subdirectory(metrology)
add_subdirectory(json)
add_subdirectory(pipeline)
add_subdirectory(dataset)
add_subdirectory(sim)
add_subdirectory(hal)
add_subdirectory(tools)
find_package(spdlog REQUIRED)  # the controller logs every failed measurement; the API its requests
add_subdirectory(controller)
add_subdirectory(api)

# pmdd: main builds the object graph from the config (docs/config.md).
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBSYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_executable(pmdd pmdd.cpp)
target_link_libraries(pmdd PRIVATE pmd_controller pmd_api CLI11::CLI11 spdlog::spdlog PkgConfig::LIBSYSTEMD)
pmd_warnings(pmdd)
