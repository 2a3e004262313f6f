# rig/: the ViSP Viper 850 + RealSense D435 backend. Built only where ViSP has both drivers.
if(SOFTSERVO_WITH_RIG)
  find_package(VISP QUIET)
  if(VISP_FOUND AND VISP_HAVE_VIPER850 AND VISP_HAVE_REALSENSE2)
    message(STATUS "softservo: ViSP with Viper850 + RealSense2 found, but the rig backend is not written yet")
  else()
    message(STATUS "softservo: rig backend off (needs ViSP built with Viper850 and RealSense2 support)")
  endif()
endif()
