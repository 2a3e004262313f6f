# sim/: truth model world, virtual robot, force sensor, oracle sensing, virtual RGB-D camera,
# the scenario struct and the experiment wiring (scenario + meshes -> models, world, CoarseSetup)
add_library(softservo_sim world.cc truth_implicit.cc virtual_camera.cc camera_world.cc scenario.cc experiment.cc)
add_library(softservo::sim ALIAS softservo_sim)
target_include_directories(softservo_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_sim PUBLIC softservo::loop softservo::camera_sensing softservo::mesh softservo::render
                                          nlohmann_json::nlohmann_json)
