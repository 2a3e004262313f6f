cmake_minimum_required(VERSION 3.25)
project(softservo VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(SOFTSERVO_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SOFTSERVO_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(SOFTSERVO_WITH_RIG "Build the ViSP hardware backend (needs ViSP with Viper850 + RealSense2)" ON)
option(SOFTSERVO_SANITIZE "Build with address + undefined sanitizers" OFF)

# Reproducible floating point everywhere: no FMA contraction, no fast-math.
# No -march=native: Debian's PCL is built without it and Eigen's alignment must match.
add_compile_options(-Wall -Wextra -Wpedantic -ffp-contract=off -fno-fast-math)
if(SOFTSERVO_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  # under ASan Eigen switches to its own aligned malloc, Debian's PCL does not: without
  # this PCL's RANSAC frees Eigen memory with the wrong allocator
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

# Version string recorded in every run summary: regenerated at every build (not only at
# configure time), see cmake/version.cmake and tools/version.h.
set(SOFTSERVO_VERSION_HEADER ${PROJECT_BINARY_DIR}/generated/softservo_version.h)
add_custom_target(softservo_version
                  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${SOFTSERVO_VERSION_HEADER}
                          -DVERSION=${PROJECT_VERSION} -P ${PROJECT_SOURCE_DIR}/cmake/version.cmake
                  BYPRODUCTS ${SOFTSERVO_VERSION_HEADER}
                  COMMENT "softservo version"
                  VERBATIM)

add_subdirectory(core)
add_subdirectory(io)
add_subdirectory(sim)
add_subdirectory(render)
add_subdirectory(rig)
add_subdirectory(scenario)
add_subdirectory(tools)

# the oracles and helpers that only tests and benches link (tests/support)
if(SOFTSERVO_BUILD_TESTS OR SOFTSERVO_BUILD_BENCH)
  add_subdirectory(tests/support)
endif()
if(SOFTSERVO_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SOFTSERVO_BUILD_BENCH)
  add_subdirectory(bench)
endif()
