# the plan: the model's static equilibrium with the tool held, its derivative, and the
# constrained Gauss-Newton on the tool position (feasibility before anything moves)
add_library(softservo_plan static_equilibrium.cc energy_equilibrium.cc tool_plan.cc)
add_library(softservo::plan ALIAS softservo_plan)
target_include_directories(softservo_plan PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_plan PUBLIC softservo::model)
