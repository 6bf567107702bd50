# The hardware layer (docs/hardware.md): interfaces and config in pmd_hal_core,
# one library per backend folder (the only place its vendor headers are
# included), and pmd_hal, which registers them all by name.
add_library(pmd_hal_core STATIC frame.cpp config.cpp stage_config.cpp registry.cpp thread_priority.cpp starvation_guard.cpp)
target_include_directories(pmd_hal_core PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
target_link_libraries(pmd_hal_core PUBLIC pmd_core pmd_json nlohmann_json::nlohmann_json Threads::Threads)
pmd_warnings(pmd_hal_core)

add_library(pmd_hal_sim STATIC sim/world.cpp sim/devices.cpp sim/sim_wafer.cpp sim/line_tap.cpp)
target_link_libraries(pmd_hal_sim PUBLIC pmd_hal_core pmd_sim pmd_analysis PRIVATE pmd_dataset)
pmd_warnings(pmd_hal_sim)

add_library(pmd_hal_camera_software STATIC camera_software/trigger.cpp)
target_link_libraries(pmd_hal_camera_software PUBLIC pmd_hal_core)
pmd_warnings(pmd_hal_camera_software)

add_library(pmd_hal STATIC backends.cpp)
target_link_libraries(pmd_hal PUBLIC pmd_hal_core PRIVATE pmd_hal_sim pmd_hal_camera_software)
pmd_warnings(pmd_hal)

find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBMODBUS REQUIRED IMPORTED_TARGET libmodbus)
add_library(pmd_hal_modbus STATIC modbus/stage_io.cpp)
target_link_libraries(pmd_hal_modbus PUBLIC pmd_hal_core PRIVATE PkgConfig::LIBMODBUS)
pmd_warnings(pmd_hal_modbus)
target_link_libraries(pmd_hal PRIVATE pmd_hal_modbus)

pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)
add_library(pmd_hal_aravis STATIC aravis/camera.cpp)
target_link_libraries(pmd_hal_aravis PUBLIC pmd_hal_core PRIVATE PkgConfig::ARAVIS)
pmd_warnings(pmd_hal_aravis)
# GLib's type-check and callback macros expand to C casts inside our code.
target_compile_options(pmd_hal_aravis PRIVATE -Wno-old-style-cast)
target_link_libraries(pmd_hal PRIVATE pmd_hal_aravis)

pkg_check_modules(LIBGPIOD REQUIRED IMPORTED_TARGET libgpiod)
add_library(pmd_hal_gpiod STATIC gpiod/lines.cpp)
target_link_libraries(pmd_hal_gpiod PUBLIC pmd_hal_core PRIVATE PkgConfig::LIBGPIOD)
pmd_warnings(pmd_hal_gpiod)
target_link_libraries(pmd_hal PRIVATE pmd_hal_gpiod)

pkg_check_modules(LIBDRM REQUIRED IMPORTED_TARGET GLOBAL libdrm)
add_library(pmd_hal_drm STATIC drm/display.cpp)
target_link_libraries(pmd_hal_drm PUBLIC pmd_hal_core PRIVATE PkgConfig::LIBDRM)
pmd_warnings(pmd_hal_drm)
target_link_libraries(pmd_hal PRIVATE pmd_hal_drm)
