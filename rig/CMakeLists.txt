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
