# Dependencies point one way: metrology <- sim <- hal <- controller.
# json/ (field helpers) serves dataset/ and sim/; dataset/ (file formats)
# sits beside sim: both build on metrology.
add_subdirectory(base)
add_subdirectory(metrology)
add_subdirectory(json)
add_subdirectory(pipeline)
add_subdirectory(dataset)
add_subdirectory(sim)
add_subdirectory(hal)
add_subdirectory(tools)
find_package(spdlog REQUIRED)  # the controller logs every failed measurement; the API its requests
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBSYSTEMD REQUIRED IMPORTED_TARGET GLOBAL libsystemd)  # sd_notify (pmdd), the journal (the log)
add_subdirectory(controller)
add_subdirectory(api)

# pmdd: main builds the object graph from the config (docs/config.md).
add_executable(pmdd pmdd.cpp)
target_link_libraries(pmdd PRIVATE pmd_version pmd_controller pmd_api CLI11::CLI11 spdlog::spdlog PkgConfig::LIBSYSTEMD)
pmd_warnings(pmdd)

# --- install: the daemon as a service (docs/packaging.md) ---
# Component "daemon": pmdd and pmdd-hw-check, the docs, the example config
# for a real tool, and (below) the unit and the shipped config.
install(TARGETS pmdd pmdd-hw-check RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT daemon)
install(FILES config/real-tool.json DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples COMPONENT daemon)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR} COMPONENT daemon)
# The unit names the install's own paths, and the config goes to /etc
# under the prefix /usr (the package) and to <prefix>/etc under any other:
# both are known only at install time (`cmake --install --prefix`, CPack's
# /usr), so they are worked out then rather than at configure time.
install(CODE "
  if(CMAKE_INSTALL_PREFIX STREQUAL \"/usr\")
    set(PMD_SYSCONFDIR /etc)
  else()
    set(PMD_SYSCONFDIR \"\${CMAKE_INSTALL_PREFIX}/etc\")
  endif()
  set(PMD_BINDIR \"\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_BINDIR}\")
  configure_file(\"${CMAKE_CURRENT_SOURCE_DIR}/pmdd.service.in\" \"${CMAKE_CURRENT_BINARY_DIR}/install/pmdd.service\" @ONLY)
  file(INSTALL \"${CMAKE_CURRENT_BINARY_DIR}/install/pmdd.service\" DESTINATION \"\${CMAKE_INSTALL_PREFIX}/lib/systemd/system\")
  file(INSTALL \"${CMAKE_CURRENT_SOURCE_DIR}/config/config.json\" DESTINATION \"\${PMD_SYSCONFDIR}/pmdd\")
" COMPONENT daemon)
