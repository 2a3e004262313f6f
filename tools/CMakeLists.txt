# tools/: adapters at the edge (file formats, scenarios, the softservo command).
add_subdirectory(io)

# the experiment: scenario -> models + simulated world
add_library(softservo_experiment scenario.cc scan.cc)
add_library(softservo::experiment ALIAS softservo_experiment)
target_include_directories(softservo_experiment PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_experiment PUBLIC softservo::sim softservo::io)

add_executable(softservo softservo_main.cc mesh_command.cc run_command.cc scan_command.cc)
target_compile_definitions(softservo PRIVATE SOFTSERVO_VERSION="${SOFTSERVO_VERSION_STRING}")
target_link_libraries(softservo PRIVATE softservo::experiment softservo::io CLI11::CLI11)
