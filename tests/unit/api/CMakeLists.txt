# pmdd's gRPC service (firmware/api) through real channels on the simulated tool.
find_package(spdlog REQUIRED)
pmd_add_test(test_api test_api.cpp)
target_link_libraries(test_api PRIVATE pmd_api pmd_dataset spdlog::spdlog)
