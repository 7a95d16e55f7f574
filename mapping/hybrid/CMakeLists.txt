# The hybrid pass (the first paper's method): structure planes, clusters, recognition against the
# model library's view signatures, meshes of the rest. PCL-free public header (pass.h);
# segmentation, features and surface stay in its .cc files.
add_library(hybridmap_hybrid STATIC
  options.cc
  pass.cc
  structure.cc
  recognition.cc
  library.cc
  mesh.cc)
target_include_directories(hybridmap_hybrid PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_hybrid
  PUBLIC hybridmap_core Eigen3::Eigen absl::status absl::statusor
  PRIVATE hybridmap_mapping_geometry absl::strings absl::str_format nlohmann_json::nlohmann_json)
hybridmap_use_pcl(hybridmap_hybrid)
hybridmap_set_warnings(hybridmap_hybrid)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME hybrid_test
    SOURCES pass_test.cc real_scans_test.cc
    LIBS hybridmap_hybrid hybridmap_hybrid_testing hybridmap_sim_signatures hybridmap_io
         hybridmap_mapping_geometry
    TIMEOUT 120)
  target_compile_definitions(hybrid_test PRIVATE HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
