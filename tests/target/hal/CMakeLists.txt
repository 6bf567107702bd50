# HAL backends that need real kernel drivers, run in the target rig
# (tests/target/README.md): gpiod against gpio-sim, drm against bochs-drm.
# Each binary runs whole in one VM.
foreach(t gpiod drm)
  add_executable(test_target_${t} test_target_${t}.cpp)
  target_link_libraries(test_target_${t} PRIVATE pmd_hal GTest::gtest_main)
  target_include_directories(test_target_${t} PRIVATE ${PROJECT_SOURCE_DIR}/tests/common ${CMAKE_CURRENT_SOURCE_DIR})
  pmd_warnings(test_target_${t})
  pmd_add_target_test(NAME target_hal_${t} COMMAND $<TARGET_FILE:test_target_${t}> TIMEOUT 240)
endforeach()
target_link_libraries(test_target_drm PRIVATE pmd_fringe PkgConfig::LIBDRM)
