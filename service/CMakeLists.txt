# service/: the gRPC handlers. Each parses and checks its request, calls the engine and the store,
# and answers; wire <-> domain conversion lives in proto/wire.h and conversion.h.
add_library(hybridmap_service STATIC
  access_control.cc
  access_policy.cc
  access_service.cc
  access_token.cc
  ack_stream.cc
  admin_service.cc
  answer_pages.cc
  conversion.cc
  daemon_options.cc
  ingest_quota.cc
  ingest_service.cc
  query_args.cc
  query_grid.cc
  query_localize.cc
  query_lane.cc
  query_map_info.cc
  query_objects.cc
  query_service.cc
  reflection_gate.cc
  tile_encoding.cc
  scan_intake.cc
  stream_watchdog.cc
  server_security.cc
  status.cc)
target_include_directories(hybridmap_service PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_service
  PUBLIC hybridmap_proto hybridmap_wire hybridmap_core hybridmap_storage hybridmap_engine
         gRPC::grpc++
  PRIVATE hybridmap_export hybridmap_mapping_geometry spdlog::spdlog yaml-cpp
          nlohmann_json::nlohmann_json absl::str_format OpenSSL::Crypto)
hybridmap_set_warnings(hybridmap_service)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME service_test
    SOURCES scan_intake_test.cc daemon_options_test.cc tile_encoding_test.cc query_lane_test.cc
            access_policy_test.cc ingest_quota_test.cc
    LIBS hybridmap_service hybridmap_core)
  # Every RPC group in-process (no listening port) over the real engine and a real SQLite file.
  hybridmap_add_test(NAME handlers_test
    SOURCES handlers_test.cc
    LIBS hybridmap_service hybridmap_engine hybridmap_storage_sqlite hybridmap_client
         hybridmap_mapping_testing
    TIMEOUT 120)
  # The Query handlers in-process over a store that fails mid-answer
  # (storage/testing/faulty_map_store.h), and the Access group behind its gate.
  hybridmap_add_test(NAME query_fault_test
    SOURCES query_fault_test.cc
    LIBS hybridmap_service hybridmap_engine hybridmap_storage_sqlite hybridmap_client
         hybridmap_mapping_testing
    TIMEOUT 120)
  # The ingest handler and the map workers over a store whose commits fail (a full disk).
  hybridmap_add_test(NAME ingest_fault_test
    SOURCES ingest_fault_test.cc
    LIBS hybridmap_service hybridmap_engine hybridmap_storage_sqlite hybridmap_client
         hybridmap_mapping_testing
    TIMEOUT 300)
  hybridmap_add_test(NAME access_handlers_test
    SOURCES access_handlers_test.cc
    LIBS hybridmap_service hybridmap_storage_sqlite hybridmap_client)
endif()
