# `cmake --install` of this build into a scratch prefix, then a separate
# project that finds it with find_package(pmd) and links the exported
# targets, as a packager or an integrator would. A sanitized build's
# libraries are instrumented: the consumer gets the same -fsanitize flags.
string(REGEX MATCHALL "-fsanitize=[^ ]+" PMD_INSTALL_SANITIZE "${CMAKE_CXX_FLAGS}")
list(JOIN PMD_INSTALL_SANITIZE " " PMD_INSTALL_SANITIZE)
add_test(NAME install_consumer
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_install.sh ${PROJECT_BINARY_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/work ${CMAKE_CURRENT_SOURCE_DIR}/consumer ${CMAKE_CXX_COMPILER}
                 "${PMD_INSTALL_SANITIZE}")
set_tests_properties(install_consumer PROPERTIES TIMEOUT 600)

# The Debian package (docs/packaging.md): built by CPack from this tree and
# installed with dpkg into a scratch root (tests/install/check_package.sh).
add_test(NAME package_deb
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_package.sh ${PROJECT_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/package ${PROJECT_VERSION})
set_tests_properties(package_deb PROPERTIES TIMEOUT 900)

# The shipped configs, and bad ones, through `pmdd --check-config`.
add_test(NAME pmdd_check_config
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_configs.sh $<TARGET_FILE:pmdd> ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/configs)

# The pmdd binary's full disk (a small tmpfs in a mount namespace) and out
# of memory (an address-space limit on the running daemon): 502 and 604,
# nothing stored lost, the daemon serving on (check_pmdd_faults.py).
add_test(NAME pmdd_faults
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_pmdd_faults.py $<TARGET_FILE:pmdctl> $<TARGET_FILE:pmdd>)
set_tests_properties(pmdd_faults PROPERTIES TIMEOUT 1500 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")

# pmdd's log: native journal entries with the fault's number when systemd
# connects its stderr to the journal (this test plays journald), stderr with
# the config's levels otherwise, bad log sections refused by field.
add_test(NAME pmdd_journal
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_pmdd_journal.py $<TARGET_FILE:pmdctl> $<TARGET_FILE:pmdd>)
set_tests_properties(pmdd_journal PROPERTIES TIMEOUT 300 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
