# The SQLite implementation of the map store (storage/map_store.h): schema + migrations, maps,
# robots, sessions, scans, versioned tiles, map versions, registration results, models, the hybrid
# pass's state. The only folder that links SQLite (tools/layering/rules.txt). Its tests here are
# SQLite's own; the store contract runs on every backend in storage/contract/.

# Migrations, in order (cmake/EmbedMigrations.cmake): embedded into the library.
hybridmap_embed_migrations(
  HEADER storage/sqlite/schema_migrations.h
  NAMESPACE hybridmap::storage::internal
  GUARD HYBRIDMAP_STORAGE_SQLITE_SCHEMA_MIGRATIONS_H_
  FILES schema/v1.sql schema/v2.sql schema/v3.sql schema/v4.sql schema/v5.sql schema/v6.sql schema/v7.sql)

add_library(hybridmap_storage_sqlite STATIC
  sqlite_map_store.cc
  process_lock.cc
  sqlite.cc
  versioned_tiles.cc
  hybrid_store.cc
  access_store.cc
  backup.cc)
target_include_directories(hybridmap_storage_sqlite
  PUBLIC ${PROJECT_SOURCE_DIR}
  PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(hybridmap_storage_sqlite
  PUBLIC hybridmap_storage hybridmap_core absl::status absl::statusor absl::strings
         absl::synchronization
  PRIVATE PkgConfig::SQLITE3)
hybridmap_set_warnings(hybridmap_storage_sqlite)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME storage_test
    SOURCES sqlite_map_store_test.cc sqlite_test.cc schema_migration_test.cc process_lock_test.cc
            backup_test.cc
    LIBS hybridmap_storage_sqlite)
  # The migration test builds a version 1 file from the embedded v1 script.
  target_include_directories(storage_test PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
endif()
