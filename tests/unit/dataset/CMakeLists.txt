# File formats and durable writes (firmware/dataset).
pmd_add_test(test_files test_files.cpp)
target_link_libraries(test_files PRIVATE pmd_dataset Threads::Threads)
