# render/: the OSMesa off-screen RGB-D renderer of the virtual camera (docs/commands.md#camera).
# libOSMesa (Debian: libosmesa6-dev) exports the GL entry points itself; no libGL.
find_package(PkgConfig REQUIRED)
pkg_check_modules(OSMESA IMPORTED_TARGET osmesa)
if(NOT OSMESA_FOUND)
  message(FATAL_ERROR "render/: OSMesa not found (pkg-config module 'osmesa'); install libosmesa6-dev "
                      "(tools/install-deps.sh). The virtual camera needs it.")
endif()
message(STATUS "softservo: render/ with OSMesa ${OSMESA_VERSION} (${OSMESA_LINK_LIBRARIES})")

add_library(softservo_render offscreen_renderer.cc)
add_library(softservo::render ALIAS softservo_render)
target_include_directories(softservo_render PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_render PUBLIC Eigen3::Eigen PRIVATE PkgConfig::OSMESA)
