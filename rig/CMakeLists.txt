# rig/ (docs/architecture.md#rig): the loop on a rig. Layers, each built when what it needs is there:
#   softservo_rig       the safety layer, RigBackend, the timed arm, the ATI Net F/T (POSIX
#                       sockets) and the depth units' conversion (depth_units.h: the RealSense
#                       source's and the session's) on the device interfaces (core/devices/), the
#                       table-points and pivot calibrations (tool_calibration.h): Eigen + core only,
#                       always built; nothing of sim/ (--camera virtual is sim/virtual_lab.h,
#                       composed by tools/);
#   softservo_rig_visp  the ViSP adapters (kinematic arm on vpViper850, vpSimulatorViper850,
#                       vpRobotViper850 under VISP_HAVE_VIPER850), when
#                       find_package(VISP) succeeds; ViSP's headers only in its .cc files;
#   softservo_rig_realsense  librealsense2 frames, when find_package(realsense2) succeeds.
add_library(softservo_rig safety.cc arm_guard.cc rig_backend.cc timed_arm.cc netft_force.cc depth_units.cc tool_calibration.cc
            lab_log.cc realsense_options.cc sight_check.cc)
add_library(softservo::rig ALIAS softservo_rig)
target_include_directories(softservo_rig PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_rig PUBLIC softservo::camera_sensing softservo::control softservo::devices Threads::Threads)

set(SOFTSERVO_HAVE_VISP OFF PARENT_SCOPE)
set(SOFTSERVO_HAVE_REALSENSE OFF PARENT_SCOPE)
if(SOFTSERVO_WITH_RIG)
  find_package(VISP QUIET COMPONENTS visp_core visp_robot visp_sensor)
  if(VISP_FOUND)
    add_library(softservo_rig_visp visp_arms.cc)
    add_library(softservo::rig_visp ALIAS softservo_rig_visp)
    target_link_libraries(softservo_rig_visp PUBLIC softservo::rig PRIVATE ${VISP_LIBRARIES})
    target_include_directories(softservo_rig_visp SYSTEM PRIVATE ${VISP_INCLUDE_DIRS})
    target_compile_definitions(softservo_rig_visp PUBLIC SOFTSERVO_HAVE_VISP=1)
    set(SOFTSERVO_HAVE_VISP ON PARENT_SCOPE)
    if(VISP_HAVE_VIPER850)
      message(STATUS "softservo: rig with ViSP ${VISP_VERSION} and the Viper 850 driver")
    else()
      message(STATUS "softservo: rig with ViSP ${VISP_VERSION}; no Viper 850 driver (--arm viper850 refused)")
    endif()
  else()
    message(STATUS "softservo: rig without ViSP (no arm adapters; install libvisp-dev)")
  endif()
  find_package(realsense2 QUIET)
  if(realsense2_FOUND)
    add_library(softservo_rig_realsense realsense_frames.cc)
    add_library(softservo::rig_realsense ALIAS softservo_rig_realsense)
    target_link_libraries(softservo_rig_realsense PUBLIC softservo::rig PRIVATE realsense2::realsense2)
    target_compile_definitions(softservo_rig_realsense PUBLIC SOFTSERVO_HAVE_REALSENSE=1)
    set(SOFTSERVO_HAVE_REALSENSE ON PARENT_SCOPE)
    message(STATUS "softservo: rig with librealsense2 ${realsense2_VERSION}")
  else()
    message(STATUS "softservo: rig without librealsense2 (--camera realsense refused)")
  endif()
else()
  message(STATUS "softservo: SOFTSERVO_WITH_RIG=OFF: no arm adapters and no RealSense (every --arm and --camera "
                 "realsense refused; the tests that move an arm left out)")
endif()

# --- eye-to-hand calibration (docs/commands.md#calibrate): AprilTag poses + ViSP's hand-eye solver.
# ViSP only in rig/calibration.cc; built whenever ViSP is found (Debian: libvisp-dev).
find_package(VISP QUIET COMPONENTS visp_core visp_vision visp_detection)
if(VISP_FOUND)
  add_library(softservo_rig_calibration calibration.cc)
  add_library(softservo::rig_calibration ALIAS softservo_rig_calibration)
  target_include_directories(softservo_rig_calibration PUBLIC ${PROJECT_SOURCE_DIR})
  target_include_directories(softservo_rig_calibration SYSTEM PRIVATE ${VISP_INCLUDE_DIRS})
  target_link_libraries(softservo_rig_calibration PUBLIC Eigen3::Eigen PRIVATE visp_core visp_vision visp_detection)
  message(STATUS "softservo: eye-to-hand calibration with ViSP ${VISP_VERSION}")
else()
  message(STATUS "softservo: no ViSP: `softservo calibrate` is built without its solver (libvisp-dev)")
endif()

# --- recorded sessions (docs/commands.md#record): the recorder, the reader, the session's frame
# source and the replay backend; OpenCV (PNG) only in session.cc
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(softservo_rig_session session.cc)
add_library(softservo::rig_session ALIAS softservo_rig_session)
target_include_directories(softservo_rig_session PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(softservo_rig_session SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(softservo_rig_session PUBLIC softservo::camera_sensing
                      PRIVATE softservo::rig nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs)
