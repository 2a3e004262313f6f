add_library(softservo_model msm.cc spring_kernel.cc propagation.cc propagation_packed.cc static_gamma.cc
            propagation_multi.cc static_gamma_multi.cc embedding.cc)
add_library(softservo::model ALIAS softservo_model)
target_include_directories(softservo_model PUBLIC ${PROJECT_SOURCE_DIR})
find_package(Threads REQUIRED)
target_link_libraries(softservo_model PUBLIC softservo::mesh Eigen3::Eigen Threads::Threads)
