find_package(GTest REQUIRED)
include(GoogleTest)

# Every GoogleTest case gets a CTest TIMEOUT (gtest_discover_tests sets none: a hang
# would wait CTest's 1500 s): TIMEOUT seconds; unless given, 300 for a `unit` case, 900
# for the others (regression, gmsh, render: meshing and settling on a loaded machine).
function(softservo_test name)
  cmake_parse_arguments(T "" "LABEL;TIMEOUT" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gmock GTest::gtest_main)
  if(NOT T_LABEL)
    set(T_LABEL unit)
  endif()
  if(NOT T_TIMEOUT)
    if(T_LABEL STREQUAL "unit")
      set(T_TIMEOUT 300)
    else()
      set(T_TIMEOUT 900)
    endif()
  endif()
  gtest_discover_tests(${name} PROPERTIES LABELS ${T_LABEL} TIMEOUT ${T_TIMEOUT} DISCOVERY_TIMEOUT 60)
endfunction()

softservo_test(msm_test SOURCES core/msm_test.cc LIBS softservo::test_support)
softservo_test(propagation_test SOURCES core/propagation_test.cc LIBS softservo::test_support)
softservo_test(controllers_test SOURCES core/controllers_test.cc LIBS softservo::control softservo::test_support)
softservo_test(pa_law_test SOURCES core/pa_law_test.cc LIBS softservo::loop)
# several feature points and several manipulated points: the stacked gamma and the laws (docs/multipoint.md)
softservo_test(multipoint_model_test SOURCES core/multipoint_model_test.cc LIBS softservo::test_support)
softservo_test(multipoint_law_test SOURCES core/multipoint_law_test.cc LIBS softservo::control)
softservo_test(loop_test SOURCES core/loop_test.cc LIBS softservo::loop)
softservo_test(task_test SOURCES core/task_test.cc LIBS softservo::task)
softservo_test(mesh_test SOURCES core/mesh_test.cc LIBS softservo::mesh)
softservo_test(gmsh_io_test SOURCES tools/gmsh_io_test.cc LIBS softservo::io LABEL gmsh)
softservo_test(msm_fast_test SOURCES core/msm_fast_test.cc LIBS softservo::test_support)
# core/model allocates nothing inside a frame (counts operator new after a warm-up call)
softservo_test(model_allocation_test SOURCES core/model_allocation_test.cc support/count_allocations.cc LIBS softservo::test_support)
softservo_test(enum_names_test SOURCES core/enum_names_test.cc)
target_include_directories(enum_names_test PRIVATE ${PROJECT_SOURCE_DIR})
softservo_test(two_threads_test SOURCES core/two_threads_test.cc LIBS Threads::Threads)
target_include_directories(two_threads_test PRIVATE ${PROJECT_SOURCE_DIR})
softservo_test(scenario_test SOURCES tools/scenario_test.cc LIBS softservo::experiment LABEL regression)
softservo_test(json_file_test SOURCES tools/json_file_test.cc LIBS softservo::io)
softservo_test(multipoint_scenario_test SOURCES tools/multipoint_scenario_test.cc LIBS softservo::experiment)
# calib.json merged by each calibration step, never overwritten
softservo_test(calibration_file_test SOURCES tools/calibration_file_test.cc LIBS softservo::io)
target_compile_definitions(scenario_test PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_test(NAME signals_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/signals_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(signals_test PROPERTIES LABELS "unit" TIMEOUT 600)
# comments cite code or docs anchors, never tracker numbers
add_test(NAME no_tracker_refs_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/no_tracker_refs_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(no_tracker_refs_test PROPERTIES LABELS "unit")
# the stall rule's margin on the committed sweeps (docs/report.md#stall-margin)
add_test(NAME stall_margin_gate_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/stall_margin_gate_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(stall_margin_gate_test PROPERTIES LABELS "unit")
add_test(NAME cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/cli_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(cli_test PROPERTIES LABELS "unit" TIMEOUT 300)
add_test(NAME outcome_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/outcome_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(outcome_test PROPERTIES LABELS "regression" TIMEOUT 900)
add_test(NAME probe_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/probe_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(probe_test PROPERTIES LABELS "regression" TIMEOUT 900)
add_test(NAME stall_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/stall_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(stall_test PROPERTIES LABELS "regression" TIMEOUT 600)
add_test(NAME multipoint_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/multipoint_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(multipoint_test PROPERTIES LABELS "regression" TIMEOUT 900)
softservo_test(offscreen_renderer_test SOURCES render/offscreen_renderer_test.cc LIBS softservo::render LABEL render)
target_compile_definitions(offscreen_renderer_test PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
softservo_test(fast_random_test SOURCES sim/fast_random_test.cc LIBS softservo::sim)
softservo_test(world_test SOURCES sim/world_test.cc LIBS softservo::sim)
softservo_test(truth_probe_test SOURCES sim/truth_probe_test.cc LIBS softservo::sim softservo::test_support)
softservo_test(truth_implicit_test SOURCES sim/truth_implicit_test.cc LIBS softservo::sim)
softservo_test(virtual_camera_test SOURCES sim/virtual_camera_test.cc support/count_allocations.cc LIBS softservo::sim LABEL render)
softservo_test(virtual_camera_ball_test SOURCES sim/virtual_camera_ball_test.cc LIBS softservo::sim softservo::io LABEL gmsh)
# perception_test sets OpenCV's thread count to show the results do not depend on it
find_package(OpenCV 4 REQUIRED COMPONENTS core)
# and compares the voxel filter with pcl::VoxelGrid (PCL's filters, found as below)
find_path(PCL_FILTERS_INCLUDE_DIR pcl/filters/voxel_grid.h PATH_SUFFIXES pcl-1.13 pcl-1.12 pcl-1.11 pcl-1.10)
find_library(PCL_FILTERS_LIB pcl_filters)
softservo_test(perception_test SOURCES core/perception_test.cc
               LIBS softservo::perception opencv_core ${PCL_FILTERS_LIB} pcl_common)
target_include_directories(perception_test SYSTEM PRIVATE ${PCL_FILTERS_INCLUDE_DIR} /usr/include/eigen3)

# core/correction; PCL only here, to compare the ICP with pcl::IterativeClosestPoint.
# PCL's CMake config pulls in VTK (through pcl_2d), whose MPI target needs the C
# language; this test needs only four PCL libraries, found directly.
# Label gmsh: the convergence test meshes the half ellipsoid with Gmsh.
find_path(PCL_REGISTRATION_INCLUDE_DIR pcl/registration/icp.h PATH_SUFFIXES pcl-1.13 pcl-1.12 pcl-1.11 pcl-1.10)
find_library(PCL_COMMON_LIB pcl_common)
find_library(PCL_REGISTRATION_LIB pcl_registration)
find_library(PCL_KDTREE_LIB pcl_kdtree)
find_library(PCL_SEARCH_LIB pcl_search)
if(NOT PCL_REGISTRATION_INCLUDE_DIR OR NOT PCL_COMMON_LIB OR NOT PCL_REGISTRATION_LIB)
  message(FATAL_ERROR "PCL not found (pcl/registration/icp.h: ${PCL_REGISTRATION_INCLUDE_DIR}, "
                      "pcl_registration: ${PCL_REGISTRATION_LIB}). On Debian install libpcl-dev.")
endif()
softservo_test(correction_test SOURCES core/correction_test.cc
               LIBS softservo::correction softservo::loop softservo::test_support softservo::io
                    ${PCL_REGISTRATION_LIB} ${PCL_SEARCH_LIB} ${PCL_KDTREE_LIB} ${PCL_COMMON_LIB} LABEL gmsh)
target_include_directories(correction_test SYSTEM PRIVATE ${PCL_REGISTRATION_INCLUDE_DIR})
add_test(NAME sensing_fault_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/sensing_fault_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(sensing_fault_test PROPERTIES LABELS "camera" TIMEOUT 600)
add_test(NAME hidden_marker_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/hidden_marker_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(hidden_marker_test PROPERTIES LABELS "camera" TIMEOUT 900)
softservo_test(sweep_spec_test SOURCES tools/sweep_spec_test.cc LIBS softservo::sweep)
target_compile_definitions(sweep_spec_test PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_test(NAME sweep_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/sweep_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(sweep_test PROPERTIES LABELS "unit" TIMEOUT 600)
add_test(NAME slurm_cluster_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/slurm_cluster.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(slurm_cluster_test PROPERTIES LABELS "cluster" TIMEOUT 600)

# softservo report: Table I numbers from fake run folders; the command on a fixture (with plots)
softservo_test(report_test SOURCES tools/report_test.cc LIBS softservo::report softservo::io)
add_test(NAME report_cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/report_cli_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(report_cli_test PROPERTIES LABELS "unit" TIMEOUT 120)
add_test(NAME camera_outcome_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/camera_outcome_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(camera_outcome_test PROPERTIES LABELS "camera;regression" TIMEOUT 1500)

# tools/video_writer (video.mp4 of camera runs); OpenCV's videoio reads the videos back
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc videoio)
softservo_test(video_writer_test SOURCES tools/video_writer_test.cc LIBS softservo::video opencv_core opencv_imgproc opencv_videoio LABEL camera)
target_include_directories(video_writer_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
add_executable(video_probe tools/video_probe.cc)
target_include_directories(video_probe SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(video_probe PRIVATE opencv_core opencv_videoio)
add_test(NAME video_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/video_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR} $<TARGET_FILE:video_probe>)
set_tests_properties(video_test PROPERTIES LABELS "camera" TIMEOUT 600)
add_test(NAME paper_regress_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/paper_regress_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(paper_regress_test PROPERTIES LABELS "regression" TIMEOUT 900)

# the coarse model from the camera (docs/commands.md#scan): height field + Gmsh on synthetic
# clouds, and the whole scan of a settled truth through the virtual camera
softservo_test(scan_mesh_test SOURCES tools/scan_mesh_test.cc LIBS softservo::io softservo::perception LABEL gmsh)
softservo_test(scan_test SOURCES tools/scan_test.cc LIBS softservo::experiment LABEL camera)
target_compile_definitions(scan_test PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
softservo_test(truth_response_test SOURCES tools/truth_response_test.cc LIBS softservo::experiment LABEL gmsh)
target_compile_definitions(truth_response_test PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# the battery of bad inputs and faults (docs/commands.md#exit), a CTest per category (tests/tools/reliability_battery.sh;
# the full-disk cases mount small tmpfs and the unwritable-folder case runs as nobody: as root only, else skipped)
foreach(category syntax numbers ranges bases sizes paths disk cache signals)
  add_test(NAME reliability_${category}
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/reliability_battery.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR} ${category})
  set_tests_properties(reliability_${category} PROPERTIES LABELS "unit" TIMEOUT 600)
endforeach()
# docs/commands.md#calibrate: eye-to-hand calibration (ViSP), the drawn tag; the command end to end
# (its rig and --capture steps need ViSP's arms, softservo_rig_visp: not built with
# -DSOFTSERVO_WITH_RIG=OFF, and then left out: the script's third argument)
if(TARGET softservo::rig_calibration)
  softservo_test(calibration_test SOURCES rig/calibration_test.cc LIBS softservo::rig_calibration softservo::tag_image)
  if(TARGET softservo_rig_visp)
    set(calibrate_arms arms)
  else()
    set(calibrate_arms no-arms)
  endif()
  add_test(NAME calibrate_cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/calibrate_cli_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR}
                                          ${calibrate_arms})
  set_tests_properties(calibrate_cli_test PROPERTIES LABELS "camera" TIMEOUT 300)
  # the rig's guards on calibrate --capture's motion (the box before motion, the force
  # cutoff with the fake Net F/T, a hung driver call, the watchdog, the real arm refused)
  if(TARGET softservo_rig_visp)
    add_test(NAME calibrate_guards_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/calibrate_guards_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
    set_tests_properties(calibrate_guards_test PROPERTIES LABELS "camera" TIMEOUT 600)
    # --pivot / --table-points with the poses read from a simulated arm the tests jog, on a
    # pseudo-terminal; the refusals (no terminal, too few poses, collinear, one axis)
    add_test(NAME calibrate_poses_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/calibrate_poses_test.sh $<TARGET_FILE:softservo>)
    set_tests_properties(calibrate_poses_test PROPERTIES LABELS "unit" TIMEOUT 300)
  endif()
endif()
# docs/commands.md#record: record a camera run, replay it bit for bit, reject broken sessions
add_test(NAME record_replay_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/record_replay_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(record_replay_test PROPERTIES LABELS "camera" TIMEOUT 600)
# docs/commands.md#exit, docs/scenario.md: one scenario loader with origins; a bad value by --set names the --set,
# one in a file names the file and key, for rig, calibrate, replay and run (rig and calibrate where
# ViSP's arms and calibration are built)
if(TARGET softservo_rig_visp AND TARGET softservo::rig_calibration)
  set(origins_arms arms)
else()
  set(origins_arms no-arms)
endif()
add_test(NAME scenario_origins_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/scenario_origins_test.sh $<TARGET_FILE:softservo>
                                            ${PROJECT_SOURCE_DIR} ${origins_arms})
set_tests_properties(scenario_origins_test PROPERTIES LABELS "camera" TIMEOUT 300)
# rig/: the safety layer and RigBackend on scripted parts; sessions of driver-made depth
# recorded and replayed bit for bit; the Net F/T adapter against the
# fake sensor (tests/tools/fake_netft.py on 127.0.0.1); the ViSP arms where ViSP was
# found. Label `rig` is for real hardware only (none here).
softservo_test(rig_safety_test SOURCES rig/safety_test.cc LIBS softservo::rig)
target_include_directories(rig_safety_test PRIVATE ${PROJECT_SOURCE_DIR})
# the arm's driver thread: calls serialised, the stop first, a hung call
softservo_test(rig_timed_arm_test SOURCES rig/timed_arm_test.cc LIBS softservo::rig)
target_include_directories(rig_timed_arm_test PRIVATE ${PROJECT_SOURCE_DIR})
softservo_test(rig_session_test SOURCES rig/session_test.cc LIBS softservo::rig_session softservo::rig)
softservo_test(rig_lab_log_test SOURCES rig/lab_log_test.cc LIBS softservo::rig nlohmann_json::nlohmann_json)
target_include_directories(rig_lab_log_test PRIVATE ${PROJECT_SOURCE_DIR})
softservo_test(rig_realsense_options_test SOURCES rig/realsense_options_test.cc LIBS softservo::rig)
softservo_test(rig_sight_check_test SOURCES rig/sight_check_test.cc LIBS softservo::rig)
softservo_test(rig_netft_test SOURCES rig/netft_test.cc LIBS softservo::rig)
# X_b_table from three touched points, X_e_tip from a pivot (closed form, noise, degenerate)
softservo_test(rig_tool_calibration_test SOURCES rig/tool_calibration_test.cc LIBS softservo::rig)
target_include_directories(rig_netft_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(rig_netft_test PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(TARGET softservo_rig_visp)
  softservo_test(rig_visp_test SOURCES rig/visp_arm_test.cc LIBS softservo::rig_visp)
  target_include_directories(rig_visp_test PRIVATE ${PROJECT_SOURCE_DIR})
  # the guarded arm of a command that moves the arm itself (calibrate --capture)
  softservo_test(rig_arm_guard_test SOURCES rig/arm_guard_test.cc LIBS softservo::rig_visp softservo::rig)
  target_include_directories(rig_arm_guard_test PRIVATE ${PROJECT_SOURCE_DIR})
  # vpSimulatorViper850 moves in wall time (~4 s, bounds generous for a loaded machine):
  # label `walltime`, which a loaded CI may leave out (-LE walltime)
  softservo_test(rig_viper_sim_test SOURCES rig/viper_sim_test.cc LIBS softservo::rig_visp LABEL walltime TIMEOUT 300)
  target_include_directories(rig_viper_sim_test PRIVATE ${PROJECT_SOURCE_DIR})
endif()
# the device registry (arms, cameras, force sensors by name) and the fault seam it confines
softservo_test(devices_test SOURCES tools/devices_test.cc LIBS softservo::device_registry)
foreach(part softservo_rig_visp softservo_rig_realsense)
  if(TARGET ${part})
    target_link_libraries(devices_test PRIVATE ${part})
  endif()
endforeach()
# `softservo compare`: figures and differences of two run folders with known curves, bad folders
add_test(NAME compare_cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/compare_cli_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(compare_cli_test PROPERTIES LABELS "unit" TIMEOUT 120)
# the lab's procedure end to end with stand-ins (kinematic arm, virtual camera, recorded
# session, fake Net F/T): capture -> calibration -> scan -> rig (30 s) -> replay -> compare
if(TARGET softservo::rig_calibration AND TARGET softservo_rig_visp)
  add_test(NAME rehearsal_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/rehearsal_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
  set_tests_properties(rehearsal_test PROPERTIES LABELS "regression" TIMEOUT 1500)
  # scan --camera: sessions from two camera placements merged, the crop box, bad input
  add_test(NAME scan_capture_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/scan_capture_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
  set_tests_properties(scan_capture_test PROPERTIES LABELS "camera" TIMEOUT 900)
endif()
# `softservo rig` end to end on the kinematic arm (ViSP's vpViper850 model) or
# viper850-sim: registered where ViSP's arms are built (softservo_rig_visp; not with
# -DSOFTSERVO_WITH_RIG=OFF, where every --arm is refused)
if(TARGET softservo_rig_visp)
  add_test(NAME rig_cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/rig_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
  set_tests_properties(rig_cli_test PROPERTIES LABELS "camera" TIMEOUT 900)
  # what a lab keeps: the lab log (whole lines after a SIGKILL mid-run, every stop), frame
  # timing, the RealSense options refused before any device
  add_test(NAME rig_lab_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/rig_lab_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
  set_tests_properties(rig_lab_test PROPERTIES LABELS "camera" TIMEOUT 600)
  # the rig's guards around motion: the workspace box, the refusals, the confirmation, SIGTSTP
  add_test(NAME rig_guards_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/rig_guards_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
  set_tests_properties(rig_guards_test PROPERTIES LABELS "camera" TIMEOUT 600)
  # the rig path the whole 30 s on L-F (reduced models) beside `run` with the camera: 45 s of
  # CPU (10 min of wall time at a load of 25)
  add_test(NAME rig_convergence_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/rig_convergence_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
  set_tests_properties(rig_convergence_test PROPERTIES LABELS "camera;regression" TIMEOUT 1500)
endif()
softservo_test(plan_test SOURCES core/plan_test.cc LIBS softservo::plan softservo::test_support)
# `softservo plan` as a user meets it: exit codes, plan.json's work counts, progress, budget
add_test(NAME plan_cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/plan_cli_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(plan_cli_test PROPERTIES LABELS "gmsh" TIMEOUT 600)
# the plan beside the run: `run --plan`, `run --require-feasible` (exit 5 before any frame),
# `rig` refusing an infeasible task, a sweep file's /plan
add_test(NAME predict_cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools/predict_cli_test.sh $<TARGET_FILE:softservo> ${PROJECT_SOURCE_DIR})
set_tests_properties(predict_cli_test PROPERTIES LABELS "gmsh" TIMEOUT 600)
# the plan of L-F at 2059 coarse nodes: the fast path against the direct one
softservo_test(plan_scenario_test SOURCES tools/plan_scenario_test.cc LIBS softservo::experiment softservo::test_support LABEL regression)
target_compile_definitions(plan_scenario_test PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
