# Value types, geometry and the Draco codec. No network, no disk.
add_library(hybridmap_core STATIC
  pose.cc
  point_cloud.cc
  draco_codec.cc
  hybrid_codec.cc
  hybrid_size.cc
  tile_key.cc)
target_include_directories(hybridmap_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_core
  PUBLIC Eigen3::Eigen absl::status absl::statusor absl::strings
  PRIVATE draco::draco absl::str_format)
hybridmap_set_warnings(hybridmap_core)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME core_test
    SOURCES pose_test.cc draco_codec_test.cc hybrid_codec_test.cc hybrid_size_test.cc
      parallel_for_test.cc
    LIBS hybridmap_core Threads::Threads)
endif()
