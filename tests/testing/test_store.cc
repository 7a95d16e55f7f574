#include "tests/testing/test_store.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <map>
#include <utility>

#include "storage/postgres/postgres_map_store.h"
#include "storage/postgres/testing/postgres_server.h"
#include "storage/sqlite/sqlite_map_store.h"

namespace hybridmap::testing {

bool IsPostgresUri(const std::string& db) {
  return db.rfind("postgres://", 0) == 0 || db.rfind("postgresql://", 0) == 0;
}

std::string StoreFor(const std::string& db) {
  const char* mode = std::getenv("HYBRIDMAP_E2E_STORE");
  if (mode == nullptr || std::string(mode) != "postgres" || IsPostgresUri(db)) return db;
  static std::map<std::string, std::string>* databases = new std::map<std::string, std::string>();
  if (auto it = databases->find(db); it != databases->end()) return it->second;
  std::string why_not;
  storage::testing::PostgresServer* server = storage::testing::PostgresServer::Shared(&why_not);
  if (server == nullptr) {
    ADD_FAILURE() << "HYBRIDMAP_E2E_STORE=postgres, but PostgreSQL cannot start: " << why_not;
    return db;
  }
  const std::string name = "e2e_" + std::to_string(databases->size() + 1);
  if (absl::Status s = server->CreateDatabase(name).status(); !s.ok()) {
    ADD_FAILURE() << s;
    return db;
  }
  return databases->emplace(db, server->Uri(name)).first->second;
}

absl::StatusOr<std::unique_ptr<storage::MapStore>> OpenTestStore(const std::string& db) {
  const std::string store = StoreFor(db);
  if (IsPostgresUri(store)) return storage::PostgresBackend(store).OpenWriter();
  storage::SqliteOptions options;
  options.path = store;
  options.synchronous_full = false;
  return storage::SqliteBackend(options).OpenWriter();
}

}  // namespace hybridmap::testing
