# core/correction: correction of the coarse model from the object's point cloud (IV-B).
# nanoflann (header-only) only inside the .cc; the public header is Eigen + std.
find_package(nanoflann REQUIRED)
add_library(softservo_correction correction.cc)
add_library(softservo::correction ALIAS softservo_correction)
target_include_directories(softservo_correction PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(softservo_correction PUBLIC softservo::mesh Eigen3::Eigen PRIVATE nanoflann::nanoflann)
