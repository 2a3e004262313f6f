# core/: pure computation (no files, clocks, devices, globals). Dependencies point inward.
add_subdirectory(mesh)
add_subdirectory(model)
add_subdirectory(plan)
add_subdirectory(control)
add_subdirectory(perception)
add_subdirectory(correction)
add_subdirectory(loop)
add_subdirectory(task)

# the device interfaces of the loop's edge (arm, frame source, force source): headers only
add_library(softservo_devices INTERFACE)
add_library(softservo::devices ALIAS softservo_devices)
target_include_directories(softservo_devices INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_devices INTERFACE softservo::perception)
