# io/: file formats (Gmsh .msh, VTK .vtu, STL, JSON with origins, CSV, run outputs) and
# Gmsh-based mesh generation: adapters at the edge, on core/ only (docs/architecture.md#io).
find_path(GMSH_INCLUDE_DIR gmsh.h)
find_library(GMSH_LIB gmsh)
if(NOT GMSH_INCLUDE_DIR OR NOT GMSH_LIB)
  message(FATAL_ERROR "Gmsh C++ API not found (gmsh.h: ${GMSH_INCLUDE_DIR}, libgmsh: ${GMSH_LIB}). "
                      "On Debian/Ubuntu install the package libgmsh-dev.")
endif()

add_library(softservo_io gmsh_io.cc vtu_writer.cc stl_file.cc)
add_library(softservo::io ALIAS softservo_io)
target_include_directories(softservo_io PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(softservo_io SYSTEM PRIVATE ${GMSH_INCLUDE_DIR})
target_link_libraries(softservo_io PUBLIC softservo::mesh Eigen3::Eigen PRIVATE ${GMSH_LIB})

# scenario files and run outputs
target_sources(softservo_io PRIVATE json_reader.cc json_file.cc atomic_file.cc digest.cc csv.cc run_output.cc calibration_file.cc output_folder.cc)
target_link_libraries(softservo_io PUBLIC nlohmann_json::nlohmann_json softservo::loop)
# SHA-256 (io/digest.cc) through OpenSSL's libcrypto (Debian: libssl-dev)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
target_link_libraries(softservo_io PRIVATE OpenSSL::Crypto)
