# scenario/: scenario files read into sim/scenario.h's Scenario through the key table
# (scenario_keys.h), with the origins of their values (scenario_file.h), and the coarse
# task they state; every command's loader (docs/architecture.md#scenario).
add_library(softservo_scenario scenario_keys.cc scenario_file.cc)
add_library(softservo::scenario ALIAS softservo_scenario)
target_include_directories(softservo_scenario PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_scenario PUBLIC softservo::sim softservo::task softservo::io nlohmann_json::nlohmann_json)
