# The target rig (tests/target): a qemu VM with real kernel drivers (bochs-drm,
# gpio-sim) that runs host-built test binaries. See tests/target/README.md.
#
#   pmd_add_target_test(NAME name COMMAND command [args...]
#                       [TIMEOUT seconds]        # the VM's, boot included; default 180
#                       [SHARE dir]              # default <binary dir>/<name>.share
#                       [RIG_ARGS run.sh options...]   # e.g. --display 1920x1080
#                       [LABELS labels...])
#
# registers a CTest test that runs COMMAND (generator expressions such as
# $<TARGET_FILE:x> work) as root in the rig. The test is skipped (exit 77)
# where the rig cannot run, except with PMD_TARGET_REQUIRED=1 (CI), where it
# fails. Tests of the rig never run at once: RESOURCE_LOCK target_rig (qemu
# under TCG takes a whole core).
set(PMD_TARGET_RUN ${PROJECT_SOURCE_DIR}/tests/target/run.sh CACHE INTERNAL "the target rig's runner")

function(pmd_add_target_test)
  cmake_parse_arguments(PARSE_ARGV 0 arg "" "NAME;TIMEOUT;SHARE" "COMMAND;RIG_ARGS;LABELS")
  if(NOT arg_NAME OR NOT arg_COMMAND)
    message(FATAL_ERROR "pmd_add_target_test: NAME and COMMAND are required")
  endif()
  if(arg_UNPARSED_ARGUMENTS)
    message(FATAL_ERROR "pmd_add_target_test(${arg_NAME}): unknown arguments ${arg_UNPARSED_ARGUMENTS}")
  endif()
  if(NOT arg_TIMEOUT)
    set(arg_TIMEOUT 180)
  endif()
  if(NOT arg_SHARE)
    set(arg_SHARE ${CMAKE_CURRENT_BINARY_DIR}/${arg_NAME}.share)
  endif()
  add_test(NAME ${arg_NAME}
           COMMAND ${PMD_TARGET_RUN} --timeout ${arg_TIMEOUT} --share ${arg_SHARE} ${arg_RIG_ARGS}
                   -- ${arg_COMMAND})
  # CTest's own limit also covers a first run's download and module build.
  math(EXPR ctest_timeout "${arg_TIMEOUT} + 600")
  set_tests_properties(${arg_NAME} PROPERTIES
    SKIP_RETURN_CODE 77
    RESOURCE_LOCK target_rig
    TIMEOUT ${ctest_timeout}
    LABELS "target;${arg_LABELS}")
endfunction()
