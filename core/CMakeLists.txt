# core/: pure computation (no files, clocks, devices, globals). Dependencies point inward.
add_subdirectory(mesh)
add_subdirectory(model)
add_subdirectory(control)
add_subdirectory(loop)
add_subdirectory(correction)
