# Perception of one RGB-D frame: table plane, object cloud, marker (docs/architecture.md, core/perception).
# PCL and OpenCV are PRIVATE: only the .cc files include them, the public header
# perception.h needs Eigen and std only.
# PCL's config looks for VTK (optional for the components used here), and Debian's VTK
# config fails on its MPI target; we need no VTK, so it is not searched for.
set(CMAKE_DISABLE_FIND_PACKAGE_VTK TRUE)
find_package(PCL 1.10 REQUIRED COMPONENTS common sample_consensus segmentation filters)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc)

add_library(softservo_perception perception.cc marker.cc height_field.cc)
add_library(softservo::perception ALIAS softservo_perception)
target_include_directories(softservo_perception PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(softservo_perception SYSTEM PRIVATE ${PCL_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(softservo_perception PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(softservo_perception
  PUBLIC Eigen3::Eigen softservo::mesh
  PRIVATE ${PCL_COMMON_LIBRARIES} ${PCL_SAMPLE_CONSENSUS_LIBRARIES}
          ${PCL_SEGMENTATION_LIBRARIES} ${PCL_FILTERS_LIBRARIES} opencv_core opencv_imgproc)
