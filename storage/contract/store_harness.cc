#include "storage/contract/store_harness.h"

#include <atomic>
#include <cstdlib>
#include <iostream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "storage/postgres/postgres_map_store.h"
#include "storage/postgres/testing/postgres_server.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/testing/test_util.h"

namespace hybridmap::storage::testing {
namespace {

class SqliteHarness final : public StoreHarness {
 public:
  SqliteHarness() : backend_(Options()) {}
  const MapStoreBackend& backend() const override { return backend_; }
  int schema_version() const override { return kSchemaVersion; }
  absl::Status Exec(const std::string& sql) override {
    auto db = Database::Open(path_, {});
    if (!db.ok()) return db.status();
    return (*db)->Exec(sql);
  }
  absl::StatusOr<int64_t> QueryInt64(const std::string& sql) override {
    auto db = Database::Open(path_, {true, false});
    if (!db.ok()) return db.status();
    return (*db)->QueryInt64(sql);
  }

 private:
  SqliteOptions Options() const {
    SqliteOptions options;
    options.path = path_;
    return options;
  }
  TempDir dir_;
  const std::string path_ = dir_.File("map.db");
  const SqliteBackend backend_;
};

class PostgresHarness final : public StoreHarness {
 public:
  PostgresHarness(PostgresServer* server, std::string database, const std::string& conninfo)
      : server_(server), database_(std::move(database)), backend_(conninfo) {}
  const MapStoreBackend& backend() const override { return backend_; }
  int schema_version() const override { return kPostgresSchemaVersion; }
  absl::Status Exec(const std::string& sql) override { return server_->Exec(database_, sql); }
  absl::StatusOr<int64_t> QueryInt64(const std::string& sql) override {
    return server_->QueryInt64(database_, sql);
  }

 private:
  PostgresServer* const server_;
  const std::string database_;
  const PostgresBackend backend_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<StoreHarness>> StoreHarness::Make(const std::string& backend) {
  if (backend == "sqlite") return std::unique_ptr<StoreHarness>(new SqliteHarness());
  if (backend != "postgres") return absl::InvalidArgumentError("unknown backend " + backend);
  std::string why_not;
  PostgresServer* server = PostgresServer::Shared(&why_not);
  if (server == nullptr) return absl::UnavailableError(why_not);
  static const bool said = [server] {
    std::cout << "[postgres] private server started in " << server->startup_ms()
              << " ms (initdb + pg_ctl start)\n";
    return true;
  }();
  (void)said;
  static std::atomic<int> databases{0};
  const std::string database = absl::StrCat("contract_", ++databases);
  absl::StatusOr<std::string> conninfo = server->CreateDatabase(database);
  if (!conninfo.ok()) return conninfo.status();
  return std::unique_ptr<StoreHarness>(new PostgresHarness(server, database, *conninfo));
}

std::string BackendTestName(const ::testing::TestParamInfo<std::string>& param) {
  return param.param;
}

void StoreContractTest::SetUp() {
  absl::StatusOr<std::unique_ptr<StoreHarness>> harness = StoreHarness::Make(GetParam());
  if (absl::IsUnavailable(harness.status())) {
    // CI that must run both backends sets HYBRIDMAP_REQUIRE_POSTGRES=1: no skip there.
    const char* required = std::getenv("HYBRIDMAP_REQUIRE_POSTGRES");
    if (required == nullptr || std::string(required) != "1") {
      GTEST_SKIP() << "PostgreSQL cannot start here: " << harness.status().message();
    }
  }
  ASSERT_TRUE(harness.ok()) << harness.status();
  harness_ = std::move(*harness);
  store_ = OpenStore();
  ASSERT_NE(store_, nullptr);
}

std::unique_ptr<MapStore> StoreContractTest::OpenStore(bool read_only) {
  auto store = read_only ? harness_->backend().OpenReader() : harness_->backend().OpenWriter();
  EXPECT_TRUE(store.ok()) << store.status();
  return store.ok() ? std::move(*store) : nullptr;
}

}  // namespace hybridmap::storage::testing
