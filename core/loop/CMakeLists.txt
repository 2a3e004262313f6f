add_library(softservo_loop closed_loop.cc)
add_library(softservo::loop ALIAS softservo_loop)
target_include_directories(softservo_loop PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_loop PUBLIC softservo::model softservo::control softservo::task_target)

# camera sensing (perception + correction -> Observation): its own target so that the
# physics-only code and tests never link PCL or OpenCV
add_library(softservo_camera_sensing camera_sensing.cc)
add_library(softservo::camera_sensing ALIAS softservo_camera_sensing)
target_include_directories(softservo_camera_sensing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_camera_sensing PUBLIC softservo::loop softservo::perception softservo::correction)
