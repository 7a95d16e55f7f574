# server/: the `hybridmapd` program. Options, the store (SQLite, or PostgreSQL with --store), the
# engine, the gRPC server; nothing else.
add_executable(hybridmapd hybridmapd_main.cc)
target_link_libraries(hybridmapd PRIVATE hybridmap_service hybridmap_engine hybridmap_storage_sqlite hybridmap_storage_postgres gRPC::grpc++_reflection
  CLI11::CLI11 spdlog::spdlog absl::synchronization Threads::Threads)
hybridmap_set_warnings(hybridmapd)
