// The database an end-to-end test's hybridmapd serves, for tests that also write to it directly:
// an SQLite file, or under HYBRIDMAP_E2E_STORE=postgres the PostgreSQL database standing for that
// path (one per path, on a server the test process starts), so such tests run on both backends.
#ifndef HYBRIDMAP_TESTS_TESTING_TEST_STORE_H_
#define HYBRIDMAP_TESTS_TESTING_TEST_STORE_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "storage/map_store.h"

namespace hybridmap::testing {

// `db` itself (an SQLite path or a postgres:// URI), or under HYBRIDMAP_E2E_STORE=postgres the
// URI of the PostgreSQL database standing for the SQLite path `db` (created on first use).
std::string StoreFor(const std::string& db);
bool IsPostgresUri(const std::string& db);

// A writer connection to StoreFor(db) (SQLite without fsync: a test fixture).
absl::StatusOr<std::unique_ptr<storage::MapStore>> OpenTestStore(const std::string& db);

}  // namespace hybridmap::testing

#endif  // HYBRIDMAP_TESTS_TESTING_TEST_STORE_H_
