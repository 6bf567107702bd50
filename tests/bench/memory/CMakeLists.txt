# pmdd's peak resident memory over a 300 mm pre and post, measured from
# outside the process (docs/performance.md "Memory"); the report goes to
# the build tree, and the test fails past the budgets.
add_test(NAME pmdd_memory
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/pmdd_memory.py $<TARGET_FILE:pmdctl> $<TARGET_FILE:pmdd>
                 ${PROJECT_BINARY_DIR}/pmdd-memory.json)
set_tests_properties(pmdd_memory PROPERTIES TIMEOUT 600 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
