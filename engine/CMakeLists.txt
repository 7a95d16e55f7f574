# engine/: the map service behind the RPCs, with no gRPC: map workers (registration and commits),
# the hybrid scheduler, the tile cache, the watch hub, the occupancy grid, the read-snapshot pool.
add_library(hybridmap_engine STATIC
  hybrid_models.cc
  hybrid_scheduler.cc
  localizer.cc
  map_lifecycle.cc
  map_worker.cc
  names.cc
  occupancy_grid.cc
  reader_pool.cc
  tile_cache.cc
  watch_hub.cc)
target_include_directories(hybridmap_engine PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_engine
  PUBLIC hybridmap_core hybridmap_storage hybridmap_mapping hybridmap_mapping_geometry hybridmap_hybrid absl::status
         absl::statusor absl::synchronization
  PRIVATE spdlog::spdlog nlohmann_json::nlohmann_json
          absl::strings absl::str_format Threads::Threads)
hybridmap_set_warnings(hybridmap_engine)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME engine_test
    SOURCES tile_cache_test.cc occupancy_grid_test.cc watch_hub_test.cc localizer_test.cc
            map_lifecycle_test.cc
    LIBS hybridmap_engine hybridmap_core)
  hybridmap_add_test(NAME hybrid_scheduler_test
    SOURCES hybrid_scheduler_test.cc
    LIBS hybridmap_engine hybridmap_storage_sqlite hybridmap_core
    TIMEOUT 120)
  # The real pass through the scheduler on the simulated lab (mapping/testing's lab maps).
  hybridmap_add_test(NAME hybrid_pass_engine_test
    SOURCES hybrid_pass_engine_test.cc
    LIBS hybridmap_engine hybridmap_storage_sqlite hybridmap_hybrid_testing hybridmap_mapping_geometry
         hybridmap_core
    TIMEOUT 180)
  target_compile_definitions(hybrid_pass_engine_test PRIVATE
    HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
