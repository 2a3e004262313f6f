add_library(softservo_control controllers.cc tool_limits.cc multipoint.cc)
add_library(softservo::control ALIAS softservo_control)
target_include_directories(softservo_control PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_control PUBLIC Eigen3::Eigen)
