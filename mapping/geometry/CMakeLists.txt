# PCL-free geometry: voxel downsampling, tiles, trajectory error, point index, correlative and
# global search, the planar-laser map. Cheap for storage, the engine, the CLI and tests.
add_library(hybridmap_mapping_geometry STATIC
  voxel.cc
  tiles.cc
  ate.cc
  likelihood_raster.cc
  correlative_search.cc
  global_search.cc
  point_index.cc
  planar_laser.cc
  free_space.cc)
target_include_directories(hybridmap_mapping_geometry PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_mapping_geometry
  PUBLIC hybridmap_core absl::status absl::statusor
  PRIVATE absl::flat_hash_map absl::flat_hash_set absl::strings nanoflann::nanoflann)
hybridmap_set_warnings(hybridmap_mapping_geometry)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME mapping_geometry_test
    SOURCES
      voxel_test.cc
      tiles_test.cc
      ate_test.cc
      correlative_search_test.cc
      global_search_test.cc
      point_index_test.cc
      planar_laser_test.cc
      free_space_test.cc
    LIBS hybridmap_mapping_geometry hybridmap_mapping_testing)
endif()
