# The Debian package (docs/packaging.md): `cpack -G DEB` in a build tree
# (scripts/package.sh makes a Release tree for it). One package, pmd,
# holding the daemon, the engineers' tools and the SDK; the static
# libraries of the science (component dev) stay out of it.
set(CPACK_PACKAGE_NAME pmd)
set(CPACK_PACKAGE_VENDOR "The PMD project")
set(CPACK_PACKAGE_CONTACT "PMD maintainers <pmd@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "Wafer thin-film stress mapper by phase-measuring deflectometry")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
# Installed with DESTDIR into the staging tree, so that the install sees
# the prefix /usr and puts the config in /etc (firmware/CMakeLists.txt).
set(CPACK_SET_DESTDIR ON)
set(CPACK_INSTALL_PREFIX /usr)
set(CPACK_GENERATOR DEB)
set(CPACK_STRIP_FILES ON)
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_GROUPING ALL_COMPONENTS_IN_ONE)
set(CPACK_COMPONENTS_ALL daemon tools sdk)
set(CPACK_DEBIAN_PACKAGE_NAME pmd)
set(CPACK_DEBIAN_FILE_NAME "pmd_${PROJECT_VERSION}_amd64.deb")
set(CPACK_DEBIAN_PACKAGE_ARCHITECTURE amd64)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_DESCRIPTION "Wafer thin-film stress mapper by phase-measuring deflectometry
 pmdd, the tool's controller daemon (a systemd service run as the system
 user pmd, results in /var/lib/pmdd), pmdd-hw-check, pmdctl and pmd-lab,
 and the client SDK (C++, C) for equipment software.")
# Shared-library dependencies from the binaries (dpkg-shlibdeps), and what
# the maintainer scripts call.
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "adduser, init-system-helpers")
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${PROJECT_SOURCE_DIR}/packaging/debian/postinst ${PROJECT_SOURCE_DIR}/packaging/debian/prerm
    ${PROJECT_SOURCE_DIR}/packaging/debian/postrm ${PROJECT_SOURCE_DIR}/packaging/debian/conffiles)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
include(CPack)
