# Accuracy against analytic truth or published figures (docs/accuracy.md).
pmd_add_test(test_accuracy_rc rc_section42.cpp)
target_link_libraries(test_accuracy_rc PRIVATE pmd_reconstruction pmd_sim)
pmd_add_test(test_accuracy_decode decode_sim.cpp)
target_link_libraries(test_accuracy_decode PRIVATE pmd_fringe pmd_sim)
pmd_add_test(test_accuracy_end_to_end end_to_end.cpp)
target_link_libraries(test_accuracy_end_to_end PRIVATE pmd_pipeline pmd_sim)
pmd_add_test(test_accuracy_stress stress.cpp)
target_link_libraries(test_accuracy_stress PRIVATE pmd_pipeline pmd_sim)
