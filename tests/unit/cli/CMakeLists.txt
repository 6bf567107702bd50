# pmd-lab as a user runs it: a real process, real files.
pmd_add_test(test_pmd_lab test_pmd_lab.cpp)
target_link_libraries(test_pmd_lab PRIVATE pmd_dataset)
add_dependencies(test_pmd_lab pmd-lab)
target_compile_definitions(test_pmd_lab PRIVATE PMD_LAB_PATH="$<TARGET_FILE:pmd-lab>"
                                                PMD_TEST_DATA="${PROJECT_SOURCE_DIR}/tests/data")

pmd_add_test(test_pmd_lab_stress test_pmd_lab_stress.cpp)
target_link_libraries(test_pmd_lab_stress PRIVATE pmd_results)
add_dependencies(test_pmd_lab_stress pmd-lab)
target_compile_definitions(test_pmd_lab_stress PRIVATE PMD_LAB_PATH="$<TARGET_FILE:pmd-lab>"
                                                       PMD_TEST_DATA="${PROJECT_SOURCE_DIR}/tests/data")
