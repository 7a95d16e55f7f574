# Benchmarks (Google Benchmark). Each reports its rate as items (rays, points) per second.
find_package(benchmark REQUIRED)

if(TARGET hybridmap_sim)
  add_executable(raycast_bench raycast_bench.cc)
  target_link_libraries(raycast_bench PRIVATE hybridmap_sim benchmark::benchmark)
  target_compile_definitions(raycast_bench PRIVATE
    HYBRIDMAP_LAB_SCENE="${CMAKE_CURRENT_SOURCE_DIR}/../sim/scenes/lab.json")
  hybridmap_set_warnings(raycast_bench)
endif()

# The hybrid pass on the simulated lab map, beside the naive PCL sequence (docs/hybrid.md).
if(TARGET hybridmap_hybrid_testing)
  add_executable(hybrid_bench hybrid_bench.cc)
  target_link_libraries(hybrid_bench PRIVATE
    hybridmap_hybrid hybridmap_hybrid_testing hybridmap_hybrid_baseline hybridmap_mapping_geometry
    nlohmann_json::nlohmann_json)
  target_compile_definitions(hybrid_bench PRIVATE HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  hybridmap_set_warnings(hybrid_bench)
endif()

# Query throughput beside the loopback TCP and bare SQLite rates (scripts/bench); a short smoke
# run in ctest keeps it working (no timing is asserted).
if(TARGET hybridmap_testing)
  add_executable(query_bench query_bench.cc)
  target_link_libraries(query_bench PRIVATE hybridmap_client hybridmap_storage_sqlite hybridmap_core
    hybridmap_testing PkgConfig::SQLITE3 absl::synchronization Threads::Threads
    nlohmann_json::nlohmann_json)
  target_compile_definitions(query_bench PRIVATE HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>")
  add_dependencies(query_bench hybridmapd)
  hybridmap_set_warnings(query_bench)
  if(HYBRIDMAP_BUILD_TESTS)
    add_test(NAME query_bench_smoke COMMAND query_bench --smoke)
    set_tests_properties(query_bench_smoke PROPERTIES TIMEOUT 120 LABELS bench)
  endif()
endif()

# Recognition diagnostics on the lab map: per true object, segmentation, VFH rank, hypotheses.
if(TARGET hybridmap_hybrid_testing)
  add_executable(hybrid_recognition_diag hybrid_recognition_diag.cc)
  target_link_libraries(hybrid_recognition_diag PRIVATE
    hybridmap_hybrid hybridmap_hybrid_testing hybridmap_mapping_geometry hybridmap_io)
  target_compile_definitions(hybrid_recognition_diag PRIVATE
    HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  hybridmap_set_warnings(hybrid_recognition_diag)
endif()

# The gRPC floor beside hybridmapd in query_bench (`--ab-bin`): prebuilt GetTiles answers, nothing
# else per call (bench/grpc_floor_server.cc).
if(TARGET hybridmap_service)
  add_executable(grpc_floor_server grpc_floor_server.cc)
  target_link_libraries(grpc_floor_server PRIVATE hybridmap_service hybridmap_storage_sqlite CLI11::CLI11)
  hybridmap_set_warnings(grpc_floor_server)
  if(HYBRIDMAP_BUILD_TESTS AND TARGET query_bench)
    add_test(NAME query_bench_floor_smoke
      COMMAND query_bench --smoke --no-ingest --ab-bin $<TARGET_FILE:grpc_floor_server>)
    set_tests_properties(query_bench_floor_smoke PROPERTIES TIMEOUT 120 LABELS bench)
  endif()
endif()

# Registration pipeline against the naive PCL baseline on the same runs (medians printed).
if(TARGET hybridmap_mapping_testing)
  add_executable(mapping_pipeline_bench mapping_pipeline_bench.cc)
  target_link_libraries(mapping_pipeline_bench PRIVATE
    hybridmap_mapping hybridmap_mapping_baseline hybridmap_mapping_testing hybridmap_io
    nlohmann_json::nlohmann_json)
  hybridmap_set_warnings(mapping_pipeline_bench)
endif()

# Global localisation: the branch and bound beside the exhaustive search on a 40 × 20 m floor.
if(TARGET hybridmap_mapping_testing)
  add_executable(global_search_bench global_search_bench.cc)
  target_link_libraries(global_search_bench PRIVATE
    hybridmap_mapping_geometry hybridmap_mapping_testing nlohmann_json::nlohmann_json)
  hybridmap_set_warnings(global_search_bench)
endif()

# Query.Localize through hybridmapd on simulated lab stops (the issue's figure), beside the
# exhaustive search on the same grid.
if(TARGET hybridmap_testing)
  add_executable(localize_bench localize_bench.cc)
  target_link_libraries(localize_bench PRIVATE hybridmap_client hybridmap_engine
    hybridmap_mapping_geometry hybridmap_io hybridmap_testing nlohmann_json::nlohmann_json)
  target_compile_definitions(localize_bench PRIVATE
    HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
    HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
    HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(localize_bench hybridmapd hybridmap)
  hybridmap_set_warnings(localize_bench)
endif()
