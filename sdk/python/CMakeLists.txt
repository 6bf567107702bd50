# sdk/python: the pmd Python package. Nothing to compile. In the source tree
# it finds the generated pmd.v1 modules (protocol/CMakeLists.txt, in
# ${PMD_PROTOCOL_PYTHON_DIR}/pmd/v1) through the import path (pmd/__init__.py
# joins every pmd/ directory on sys.path); for installing, this target stages
# one self-contained tree, ${PMD_SDK_PYTHON_DIR}: pyproject.toml, README.md,
# pmd/*.py and the stubs as pmd/v1, which `pip install --no-build-isolation`
# takes as it is (sdk/python/README.md).
set(PMD_SDK_PYTHON_DIR ${CMAKE_BINARY_DIR}/sdk/python CACHE INTERNAL "the staged, installable pmd Python package")

set(sdk_sources __init__.py client.py crc32c.py errors.py maps.py tiff.py tls.py tokens.py)
set(sdk_inputs)
set(sdk_outputs)
foreach(f ${sdk_sources})
  list(APPEND sdk_inputs ${CMAKE_CURRENT_SOURCE_DIR}/pmd/${f})
  list(APPEND sdk_outputs ${PMD_SDK_PYTHON_DIR}/pmd/${f})
endforeach()
set(stub_outputs)
foreach(f ${PMD_PROTOCOL_PYTHON_FILES})
  get_filename_component(name ${f} NAME)
  list(APPEND stub_outputs ${PMD_SDK_PYTHON_DIR}/pmd/v1/${name})
endforeach()

# `copy`, not `copy_if_different`: the outputs must be newer than the inputs
# afterwards, or the command would run on every build.
add_custom_command(
  OUTPUT ${sdk_outputs} ${stub_outputs} ${PMD_SDK_PYTHON_DIR}/pmd/v1/__init__.py
         ${PMD_SDK_PYTHON_DIR}/pyproject.toml ${PMD_SDK_PYTHON_DIR}/README.md
  COMMAND ${CMAKE_COMMAND} -E make_directory ${PMD_SDK_PYTHON_DIR}/pmd/v1
  COMMAND ${CMAKE_COMMAND} -E copy ${sdk_inputs} ${PMD_SDK_PYTHON_DIR}/pmd
  COMMAND ${CMAKE_COMMAND} -E copy ${PMD_PROTOCOL_PYTHON_FILES} ${PMD_SDK_PYTHON_DIR}/pmd/v1
  COMMAND ${CMAKE_COMMAND} -E touch ${PMD_SDK_PYTHON_DIR}/pmd/v1/__init__.py
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/pyproject.toml ${CMAKE_CURRENT_SOURCE_DIR}/README.md
          ${PMD_SDK_PYTHON_DIR}
  DEPENDS ${sdk_inputs} ${PMD_PROTOCOL_PYTHON_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/pyproject.toml
          ${CMAKE_CURRENT_SOURCE_DIR}/README.md
  COMMENT "sdk/python: staging the pmd package with its pmd.v1 modules"
  VERBATIM)
add_custom_target(pmd_sdk_python ALL DEPENDS ${sdk_outputs} ${stub_outputs})
add_dependencies(pmd_sdk_python pmd_protocol_python)

# The wheel a vendor installs (sdk/python/README.md "Installed"): built here
# from the staged tree by Debian's pip, setuptools and wheel with no network,
# so that installing it needs none of them, not even `wheel` in the venv
# (pip install of a source tree does: "invalid command 'bdist_wheel'").
# pip builds in the tree; its build/ and egg-info are removed first, or a
# module deleted since the last build would stay in the wheel.
set(PMD_SYSTEM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 that has Debian's python3-* test packages")
set(PMD_SDK_WHEEL_DIR ${CMAKE_BINARY_DIR}/sdk/dist CACHE INTERNAL "where the pmd wheel is built")
file(STRINGS pyproject.toml version_line REGEX "^version = ")
string(REGEX REPLACE "^version = \"([^\"]+)\"$" "\\1" PMD_SDK_PYTHON_VERSION "${version_line}")
set(PMD_SDK_WHEEL ${PMD_SDK_WHEEL_DIR}/pmd-${PMD_SDK_PYTHON_VERSION}-py3-none-any.whl CACHE INTERNAL "the pmd wheel")
add_custom_command(
  OUTPUT ${PMD_SDK_WHEEL}
  COMMAND ${CMAKE_COMMAND} -E rm -rf ${PMD_SDK_PYTHON_DIR}/build ${PMD_SDK_PYTHON_DIR}/pmd.egg-info ${PMD_SDK_WHEEL_DIR}
  COMMAND ${PMD_SYSTEM_PYTHON} -m pip wheel --quiet --no-build-isolation --no-deps --no-index
          --disable-pip-version-check --wheel-dir ${PMD_SDK_WHEEL_DIR} ${PMD_SDK_PYTHON_DIR}
  COMMAND ${CMAKE_COMMAND} -E rm -rf ${PMD_SDK_PYTHON_DIR}/build ${PMD_SDK_PYTHON_DIR}/pmd.egg-info
  DEPENDS ${sdk_outputs} ${stub_outputs}
  COMMENT "sdk/python: building the pmd wheel"
  VERBATIM)
add_custom_target(pmd_sdk_python_wheel ALL DEPENDS ${PMD_SDK_WHEEL})
add_dependencies(pmd_sdk_python_wheel pmd_sdk_python)
install(FILES ${PMD_SDK_WHEEL} DESTINATION ${CMAKE_INSTALL_DATADIR}/pmd/python COMPONENT sdk)
