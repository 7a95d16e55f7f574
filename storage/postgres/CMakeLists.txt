# The PostgreSQL implementation of the map store (storage/map_store.h), through libpq: the only
# folder that links libpq (tools/layering/rules.txt). testing/ starts a private PostgreSQL server
# for the tests.
hybridmap_embed_migrations(
  HEADER storage/postgres/schema_migrations.h
  NAMESPACE hybridmap::storage::pg_internal
  GUARD HYBRIDMAP_STORAGE_POSTGRES_SCHEMA_MIGRATIONS_H_
  FILES schema/v1.sql schema/v2.sql)

add_library(hybridmap_storage_postgres STATIC
  pg.cc
  postgres_map_store.cc
  pg_versioned_tiles.cc
  pg_hybrid_access.cc
  writer_lock.cc)
target_include_directories(hybridmap_storage_postgres
  PUBLIC ${PROJECT_SOURCE_DIR}
  PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(hybridmap_storage_postgres
  PUBLIC hybridmap_storage hybridmap_core absl::status absl::statusor absl::strings
         absl::synchronization
  PRIVATE PkgConfig::LIBPQ)
hybridmap_set_warnings(hybridmap_storage_postgres)

if(HYBRIDMAP_BUILD_TESTS)
  add_subdirectory(testing)
  hybridmap_add_test(NAME postgres_store_test
    SOURCES postgres_map_store_test.cc
    LIBS hybridmap_storage_postgres hybridmap_postgres_testing)
endif()
