# tools/: the softservo command (file formats: io/; scenario files: scenario/).

# the experiment's meshes through the cache (tools/simulated_run.h, tools/scan.h) and the
# plan of a scenario; the wiring of the experiment itself is sim/experiment.h
add_library(softservo_experiment simulated_run.cc scan.cc plan_scenario.cc)
add_library(softservo::experiment ALIAS softservo_experiment)
target_include_directories(softservo_experiment PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_experiment PUBLIC softservo::scenario softservo::sim softservo::io softservo::plan)

# video.mp4 of camera runs (OpenCV only inside video_writer.cc)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc videoio)
add_library(softservo_video video_writer.cc)
add_library(softservo::video ALIAS softservo_video)
target_include_directories(softservo_video PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(softservo_video SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(softservo_video PUBLIC Eigen3::Eigen PRIVATE opencv_core opencv_imgproc opencv_videoio)

# sweep files: expansion + validation of every run (used by the command and its tests)
add_library(softservo_sweep sweep/spec.cc)
add_library(softservo::sweep ALIAS softservo_sweep)
target_link_libraries(softservo_sweep PUBLIC softservo::experiment softservo::io)

# `softservo report`: Table I / Fig. 7 numbers (tested), plots via tools/report_plots.py
add_library(softservo_report report_command.cc report/records.cc report/paper.cc report/collect.cc
                             report/statistics.cc report/render.cc report/plots.cc)
add_library(softservo::report ALIAS softservo_report)
target_include_directories(softservo_report PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(softservo_report PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(softservo_report PUBLIC nlohmann_json::nlohmann_json CLI11::CLI11 softservo::loop PRIVATE softservo::io)

# `softservo compare`: a rig run beside the simulator's prediction (numbers here, the plot
# by tools/compare_plot.py)
add_library(softservo_compare compare_command.cc)
add_library(softservo::compare ALIAS softservo_compare)
target_include_directories(softservo_compare PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(softservo_compare PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(softservo_compare PUBLIC nlohmann_json::nlohmann_json CLI11::CLI11 PRIVATE softservo::report softservo::io)

# the device registry (devices.h: arms, cameras, force sensors by name, the virtual lab's
# among them; `rig` and `calibrate` choose from it) and the tests' fault seam it confines to
# the simulated arms (test_seams.h)
add_library(softservo_device_registry devices.cc test_seams.cc)
add_library(softservo::device_registry ALIAS softservo_device_registry)
target_include_directories(softservo_device_registry PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_device_registry PUBLIC softservo::rig softservo::devices softservo::sim
                      PRIVATE softservo::experiment softservo::rig_session)
# the arms' and the RealSense's factories where their libraries are built; those libraries
# are linked by the executable (below, after OSMesa: ViSP's libOpenGL before libOSMesa would
# take the renderer's gl* calls) and by the tests that make devices
if(TARGET softservo_rig_visp)
  target_compile_definitions(softservo_device_registry PRIVATE SOFTSERVO_HAVE_VISP_ARMS=1)
endif()
if(TARGET softservo_rig_realsense)
  target_compile_definitions(softservo_device_registry PRIVATE SOFTSERVO_HAVE_REALSENSE=1)
endif()

add_executable(softservo softservo_main.cc mesh_command.cc run_command.cc sweep_command.cc sweep/runner.cc sweep/slurm.cc scan_command.cc
                         scenario_keys_command.cc signals.cc rig_command.cc probe_command.cc
                         version.cc calibrate_command.cc calibrate_points.cc run_recording.cc replay_command.cc scan_session.cc plan_command.cc)
add_dependencies(softservo softservo_version)
target_include_directories(softservo PRIVATE ${PROJECT_BINARY_DIR}/generated)
target_link_libraries(softservo PRIVATE softservo::experiment softservo::sweep softservo::io softservo::report softservo::compare softservo::video softservo::plan softservo::device_registry CLI11::CLI11)

# docs/commands.md#calibrate: `softservo calibrate` (the tag drawn by libapriltag + OpenCV in
# tag_image.cc; the solver in rig/calibration.cc when ViSP is found)
find_path(APRILTAG_INCLUDE_DIR apriltag/tag36h11.h)
find_library(APRILTAG_LIB apriltag)
if(NOT APRILTAG_INCLUDE_DIR OR NOT APRILTAG_LIB)
  message(FATAL_ERROR "libapriltag not found (apriltag/tag36h11.h, libapriltag); install libapriltag-dev (tools/install-deps.sh)")
endif()
add_library(softservo_tag_image tag_image.cc)
add_library(softservo::tag_image ALIAS softservo_tag_image)
target_include_directories(softservo_tag_image PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(softservo_tag_image SYSTEM PRIVATE ${APRILTAG_INCLUDE_DIR} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(softservo_tag_image PUBLIC Eigen3::Eigen PRIVATE ${APRILTAG_LIB} opencv_core opencv_imgproc)
target_link_libraries(softservo PRIVATE softservo::tag_image opencv_imgcodecs opencv_imgproc)
target_include_directories(softservo SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})  # calibrate_command.cc: the views' PNGs
if(TARGET softservo::rig_calibration)
  target_link_libraries(softservo PRIVATE softservo::rig_calibration)
  target_compile_definitions(softservo PRIVATE SOFTSERVO_HAVE_VISP=1)
endif()
# docs/commands.md#record: record (run_recording.cc) and replay (replay_command.cc) sessions (rig/session.h)
target_link_libraries(softservo PRIVATE softservo::rig_session)
# `softservo rig` (rig/): the ViSP adapters and librealsense2 frames where they were built
target_link_libraries(softservo PRIVATE softservo::rig)
foreach(part softservo_rig_visp softservo_rig_realsense)
  if(TARGET ${part})
    target_link_libraries(softservo PRIVATE ${part})
  endif()
endforeach()
