add_library(softservo_loop closed_loop.cc)
add_library(softservo::loop ALIAS softservo_loop)
target_include_directories(softservo_loop PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_loop PUBLIC softservo::model softservo::control)
