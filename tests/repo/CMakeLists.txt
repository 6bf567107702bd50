# Checks on the repository itself (docs/architecture.md): the tools that
# keep its shape, each tested on planted input so that it can fail.
set(PMD_SYSTEM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 that has Debian's python3-* test packages")
add_test(NAME repo_long_functions_script
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_long_functions.py ${PROJECT_SOURCE_DIR}/scripts/long-functions.py)
