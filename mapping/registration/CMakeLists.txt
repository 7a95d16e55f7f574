# The registration pipeline: preprocessing, the local map, the scan registrar, and its fine
# matchers (matchers/: the interface and one file per method; each TU that includes PCL
# registration headers costs ~1 min of compile time).
add_library(hybridmap_mapping STATIC
  options.cc
  preprocess.cc
  local_map.cc
  scan_registrar.cc
  session_localiser.cc
  matchers/ndt.cc
  matchers/icp.cc
  matchers/gicp.cc)
target_include_directories(hybridmap_mapping PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_mapping
  PUBLIC hybridmap_mapping_geometry hybridmap_core absl::status absl::statusor absl::flat_hash_set
  PRIVATE absl::flat_hash_map absl::strings absl::str_format Threads::Threads)
hybridmap_use_pcl(hybridmap_mapping)
hybridmap_set_warnings(hybridmap_mapping)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME mapping_test
    SOURCES
      local_map_test.cc
      preprocess_test.cc
      scan_registrar_test.cc
      sim_accuracy_test.cc
      own_frame_test.cc
      session_localiser_test.cc
      real_scans_test.cc
    LIBS hybridmap_mapping hybridmap_mapping_testing hybridmap_io
    TIMEOUT 600)
  target_compile_definitions(mapping_test PRIVATE
    HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    HYBRIDMAP_BINARY_DIR="${PROJECT_BINARY_DIR}")
endif()
