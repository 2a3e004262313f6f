# core/: pure computation (no files, clocks, devices, globals). Dependencies point inward.
add_subdirectory(mesh)
add_subdirectory(model)
add_subdirectory(plan)
add_subdirectory(control)
add_subdirectory(perception)
add_subdirectory(correction)
add_subdirectory(loop)
