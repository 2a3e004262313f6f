# The task's target (one value: a fixed desired point or one from the first observation),
# its own target because the loop's setup holds it
add_library(softservo_task_target target.cc)
add_library(softservo::task_target ALIAS softservo_task_target)
target_include_directories(softservo_task_target PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_task_target PUBLIC Eigen3::Eigen)

# The coarse task (docs/architecture.md#core-task): the model on its mesh, feature,
# manipulated node, target, perception's settings and the stick; its JSON description
add_library(softservo_task coarse_task.cc task_info.cc)
add_library(softservo::task ALIAS softservo_task)
target_include_directories(softservo_task PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_task PUBLIC softservo::task_target softservo::loop softservo::model softservo::perception
                                            nlohmann_json::nlohmann_json)
