add_library(softservo_mesh tet_mesh.cc closed_surface.cc)
add_library(softservo::mesh ALIAS softservo_mesh)
target_include_directories(softservo_mesh PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_mesh PUBLIC Eigen3::Eigen)
