add_library(softservo_model msm.cc propagation.cc propagation_packed.cc static_gamma.cc)
add_library(softservo::model ALIAS softservo_model)
target_include_directories(softservo_model PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_model PUBLIC softservo::mesh Eigen3::Eigen)
