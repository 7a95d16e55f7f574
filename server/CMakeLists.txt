add_subdirectory(mapping)
# server/service: gRPC handlers, wire ↔ domain conversion, daemon options.
add_library(hybridmap_service STATIC
  service/ack_stream.cc
  service/admin_service.cc
  service/conversion.cc
  service/daemon_options.cc
  service/hybrid_models.cc
  service/hybrid_scheduler.cc
  service/ingest_service.cc
  service/map_worker.cc
  service/occupancy_grid.cc
  service/query_args.cc
  service/query_grid.cc
  service/query_lane.cc
  service/query_map_info.cc
  service/query_objects.cc
  service/query_reader_pool.cc
  service/query_service.cc
  service/tile_cache.cc
  service/tile_encoding.cc
  service/watch_hub.cc
  service/scan_intake.cc
  service/status.cc)
target_link_libraries(hybridmap_service
  PUBLIC hybridmap_proto hybridmap_wire hybridmap_core hybridmap_storage hybridmap_mapping
         hybridmap_hybrid gRPC::grpc++
  PRIVATE hybridmap_export spdlog::spdlog yaml-cpp nlohmann_json::nlohmann_json absl::str_format)
hybridmap_set_warnings(hybridmap_service)

add_executable(hybridmapd hybridmapd_main.cc)
target_link_libraries(hybridmapd PRIVATE hybridmap_service gRPC::grpc++_reflection
  CLI11::CLI11 spdlog::spdlog absl::synchronization Threads::Threads)
hybridmap_set_warnings(hybridmapd)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME service_test
    SOURCES service/scan_intake_test.cc service/daemon_options_test.cc
    LIBS hybridmap_service hybridmap_core)
  hybridmap_add_test(NAME query_units_test
    SOURCES service/tile_cache_test.cc service/tile_encoding_test.cc service/occupancy_grid_test.cc
            service/watch_hub_test.cc
            service/query_lane_test.cc
    LIBS hybridmap_service)
  hybridmap_add_test(NAME hybrid_scheduler_test
    SOURCES service/hybrid_scheduler_test.cc
    LIBS hybridmap_service hybridmap_core
    TIMEOUT 120)
  # The real pass through the scheduler on the simulated lab (server/mapping's test support).
  hybridmap_add_test(NAME hybrid_pass_service_test
    SOURCES service/hybrid_pass_service_test.cc
    LIBS hybridmap_service hybridmap_hybrid_testing hybridmap_mapping_geometry hybridmap_core
    TIMEOUT 180)
  target_compile_definitions(hybrid_pass_service_test PRIVATE
    HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
