# The client library robots embed (core + proto + gRPC; no PCL, no SQLite) and the `hybridmap` CLI.
add_library(hybridmap_client STATIC
  access_client.cc
  backoff.cc
  client.cc
  connection.cc
  hybrid_layers.cc
  object_history.cc
  proto_conversion.cc
  region_replica.cc
  region_replica_store.cc
  scan_message.cc
  scan_uploader.cc)
target_include_directories(hybridmap_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_client
  PUBLIC hybridmap_core hybridmap_proto hybridmap_wire absl::status absl::statusor absl::strings absl::synchronization
  PRIVATE PkgConfig::GRPCPP Threads::Threads)
hybridmap_set_warnings(hybridmap_client)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME client_test
    SOURCES backoff_test.cc object_history_test.cc region_replica_fake_test.cc region_replica_test.cc scan_message_test.cc
            scan_uploader_test.cc
    LIBS hybridmap_client PkgConfig::GRPCPP)
endif()
