# Checks on the repository itself (docs/architecture.md): the tools that
# keep its shape, each tested on planted input so that it can fail.
set(PMD_SYSTEM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 that has Debian's python3-* test packages")
add_test(NAME repo_long_functions_script
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_long_functions.py ${PROJECT_SOURCE_DIR}/scripts/long-functions.py)
# docs/architecture.md's arrows, on the repository and on a planted tree.
add_test(NAME repo_architecture COMMAND ${PMD_SYSTEM_PYTHON} ${PROJECT_SOURCE_DIR}/scripts/check-architecture.py --root ${PROJECT_SOURCE_DIR})
add_test(NAME repo_architecture_check_fails
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_architecture_check.py ${PROJECT_SOURCE_DIR}/scripts/check-architecture.py)
add_test(NAME repo_standalone COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_standalone.py ${PROJECT_SOURCE_DIR})
# The PLC register map's page against its header (a wire contract).
add_test(NAME repo_plc_register_map COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_plc_register_map.py ${PROJECT_SOURCE_DIR})
# No function over 80 lines where the daemon's orchestration and its edges
# live (the controller, the API, pmdctl): the redesign's limit, kept.
add_test(NAME repo_no_long_functions
         COMMAND ${PMD_SYSTEM_PYTHON} ${PROJECT_SOURCE_DIR}/scripts/long-functions.py --max 80
                 ${PROJECT_SOURCE_DIR}/firmware/controller ${PROJECT_SOURCE_DIR}/firmware/api ${PROJECT_SOURCE_DIR}/host_tools/pmdctl)
