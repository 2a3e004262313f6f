# rig/: the ViSP Viper 850 + RealSense D435 backend. Built only where ViSP has both drivers.
if(SOFTSERVO_WITH_RIG)
  find_package(VISP QUIET)
  if(VISP_FOUND AND VISP_HAVE_VIPER850 AND VISP_HAVE_REALSENSE2)
    message(STATUS "softservo: ViSP with Viper850 + RealSense2 found, but the rig backend is not written yet")
  else()
    message(STATUS "softservo: rig backend off (needs ViSP built with Viper850 and RealSense2 support)")
  endif()
endif()

# --- eye-to-hand calibration (issue 14, item 5): AprilTag poses + ViSP's hand-eye solver.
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

# --- recorded sessions (issue 14, item 6): the recorder, the reader, the session's frame
# source and the replay backend; OpenCV (PNG) only in session.cc
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(softservo_rig_session session.cc)
add_library(softservo::rig_session ALIAS softservo_rig_session)
target_include_directories(softservo_rig_session PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(softservo_rig_session SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(softservo_rig_session PUBLIC softservo::camera_sensing
                      PRIVATE nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs)
