# tools/: adapters at the edge (file formats, scenarios, the softservo command).
add_subdirectory(io)

# the experiment: scenario -> models + simulated world
add_library(softservo_experiment scenario.cc)
add_library(softservo::experiment ALIAS softservo_experiment)
target_include_directories(softservo_experiment PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_experiment PUBLIC softservo::sim softservo::io)

# sweep files: expansion + validation of every run (used by the command and its tests)
add_library(softservo_sweep sweep_spec.cc)
add_library(softservo::sweep ALIAS softservo_sweep)
target_link_libraries(softservo_sweep PUBLIC softservo::experiment softservo::io)

add_executable(softservo softservo_main.cc mesh_command.cc run_command.cc sweep_command.cc sweep_runner.cc sweep_slurm.cc)
target_compile_definitions(softservo PRIVATE SOFTSERVO_VERSION="${SOFTSERVO_VERSION_STRING}")
target_link_libraries(softservo PRIVATE softservo::experiment softservo::sweep softservo::io CLI11::CLI11)
