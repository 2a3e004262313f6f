# sim/: truth model world, virtual robot, force sensor, oracle sensing, virtual RGB-D camera,
# the scenario struct, the staged experiment builders (sim/experiment.h) and the virtual lab
# behind the device interfaces (sim/virtual_lab.h); the scan of the settled truth (sim/scan.h)
add_library(softservo_sim world.cc truth_probe.cc truth_implicit.cc virtual_camera.cc camera_world.cc scenario.cc experiment.cc scan.cc
                         virtual_lab.cc)
add_library(softservo::sim ALIAS softservo_sim)
target_include_directories(softservo_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_sim PUBLIC softservo::loop softservo::task softservo::camera_sensing softservo::devices softservo::mesh softservo::render
                                          nlohmann_json::nlohmann_json)
