# The SDK against a live pmdd of this build, each
# test with its own state directory under /tmp and no TCP port (so that
# tests run in parallel): the C++ client, the C API, pmdctl, and the
# installed package used out of tree by the examples. PMD_SDK_TEST_PMDD in
# the environment runs them with another pmdd binary.
# One binary per API, and one with both: the C library is built on the
# C++ client and both share libpmd_protocol (pmd.v1's descriptors once).
pmd_add_test(test_sdk test_sdk.cpp)
target_link_libraries(test_sdk PRIVATE pmd_sdk pmd_dataset)
target_compile_definitions(test_sdk PRIVATE PMD_PMDD="$<TARGET_FILE:pmdd>")
# The C++ client's fetch retries against a fake server that loses streams,
# corrupts chunks and changes the object (no pmdd).
pmd_add_test(test_sdk_faults test_sdk_faults.cpp)
target_link_libraries(test_sdk_faults PRIVATE pmd_sdk)
pmd_add_test(test_sdk_c test_c_api.cpp)
target_link_libraries(test_sdk_c PRIVATE pmd_sdk_c pmd_dataset pmd_sim)
target_compile_definitions(test_sdk_c PRIVATE PMD_PMDD="$<TARGET_FILE:pmdd>")
pmd_add_test(test_sdk_both test_both_sdks.cpp)
target_link_libraries(test_sdk_both PRIVATE pmd_sdk pmd_sdk_c)
target_compile_definitions(test_sdk_both PRIVATE PMD_PMDD="$<TARGET_FILE:pmdd>")
# TLS on the TCP listener (docs/api.md "TLS"): pmdd on 127.0.0.1 port 0,
# second certificates from the openssl CLI.
pmd_add_test(test_sdk_tls test_tls.cpp)
target_link_libraries(test_sdk_tls PRIVATE pmd_sdk)
target_compile_definitions(test_sdk_tls PRIVATE PMD_PMDD="$<TARGET_FILE:pmdd>")

set(PMD_SYSTEM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 that has Debian's python3-* test packages")
add_test(NAME sdk_pmdctl
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_pmdctl.py $<TARGET_FILE:pmdctl> $<TARGET_FILE:pmdd>)
set_tests_properties(sdk_pmdctl PROPERTIES TIMEOUT 300 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
# The screen calibration on the simulated tool from pmdctl, against the
# rig's truth and pmd-lab's offline fit of the same views.
add_test(NAME sdk_pmdctl_calibrate
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_pmdctl_calibrate.py $<TARGET_FILE:pmdctl> $<TARGET_FILE:pmdd>
                 $<TARGET_FILE:pmd-lab> ${PROJECT_SOURCE_DIR}/firmware/sim/scenes/wafer300_pre.json)
set_tests_properties(sdk_pmdctl_calibrate PROPERTIES TIMEOUT 900 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
add_test(NAME sdk_pmdctl_tls
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_pmdctl_tls.py $<TARGET_FILE:pmdctl> $<TARGET_FILE:pmdd>)
set_tests_properties(sdk_pmdctl_tls PROPERTIES TIMEOUT 120 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")

# `cmake --install --component sdk` into a scratch prefix, then the
# examples configured and built out of tree with find_package(PmdSdk) (and
# the C one with pkg-config), run against a pmdd the script starts: what
# an equipment vendor does (as tests/install does for the pmd package).
# A sanitized build's SDK is sanitized too: the examples are built with the
# same -fsanitize flags, as an application linking it would be.
string(REGEX MATCHALL "-fsanitize=[^ ]+" PMD_SDK_SANITIZE "${CMAKE_CXX_FLAGS}")
list(JOIN PMD_SDK_SANITIZE " " PMD_SDK_SANITIZE)
add_test(NAME sdk_install_examples
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_sdk_install.sh ${PROJECT_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/install-work
                 ${CMAKE_C_COMPILER} ${CMAKE_CXX_COMPILER} $<TARGET_FILE:pmdd> "${PMD_SDK_SANITIZE}")
set_tests_properties(sdk_install_examples PROPERTIES TIMEOUT 600 COST 300)  # started early (tests/fuzz: COST)

# The C API through Python ctypes, no compiled glue (as LabVIEW and C#
# P/Invoke call it): a whole session against a live pmdd.
add_test(NAME sdk_c_ctypes
         COMMAND ${PMD_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_ctypes.py $<TARGET_FILE:pmd_sdk_c> $<TARGET_FILE:pmdd>)
set_tests_properties(sdk_c_ctypes PROPERTIES TIMEOUT 300 ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
