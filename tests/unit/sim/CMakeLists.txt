pmd_add_test(test_sim test_rng.cpp test_surface.cpp test_trace.cpp test_render.cpp test_scene_json.cpp test_trace_cache.cpp test_parallel.cpp)
target_link_libraries(test_sim PRIVATE pmd_sim)
target_compile_definitions(test_sim PRIVATE PMD_SIM_SCENES_DIR="${PROJECT_SOURCE_DIR}/firmware/sim/scenes")
