# The map store's contract tests, run against every backend (store_harness.h): SQLite in a
# temporary file, PostgreSQL on a private server the test process starts (skipped, saying why,
# only where PostgreSQL cannot start; HYBRIDMAP_REQUIRE_POSTGRES=1 makes that a failure).
hybridmap_add_test(NAME store_contract_test
  SOURCES store_harness.cc map_store_contract_test.cc versioned_tiles_contract_test.cc
          hybrid_store_contract_test.cc access_store_contract_test.cc
          delete_map_contract_test.cc
  LIBS hybridmap_storage_sqlite hybridmap_storage_postgres hybridmap_postgres_testing
  TIMEOUT 600)
