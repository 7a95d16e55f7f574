# Test support: a private PostgreSQL server per test process (postgres_server.h).
add_library(hybridmap_postgres_testing STATIC postgres_server.cc)
target_include_directories(hybridmap_postgres_testing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_postgres_testing
  PUBLIC absl::status absl::statusor absl::strings
  PRIVATE hybridmap_core PkgConfig::LIBPQ)
hybridmap_set_warnings(hybridmap_postgres_testing)
