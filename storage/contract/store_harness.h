// The map store's contract tests run against every backend: a StoreHarness gives a test a fresh,
// empty database of one backend ("sqlite": a file in a temporary directory; "postgres": a new
// database on the test process's private PostgreSQL server, storage/postgres/testing/), and
// out-of-band SQL on it for what the contract cannot do itself (count rows, damage a payload).
// StoreContractTest is the parameterised fixture; INSTANTIATE_STORE_CONTRACT runs a suite on both.
#ifndef HYBRIDMAP_STORAGE_CONTRACT_STORE_HARNESS_H_
#define HYBRIDMAP_STORAGE_CONTRACT_STORE_HARNESS_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "gtest/gtest.h"
#include "storage/map_store.h"

namespace hybridmap::storage::testing {

class StoreHarness {
 public:
  // UNAVAILABLE when the backend cannot run here (PostgreSQL not installed or not starting).
  static absl::StatusOr<std::unique_ptr<StoreHarness>> Make(const std::string& backend);
  virtual ~StoreHarness() = default;

  virtual const MapStoreBackend& backend() const = 0;
  // The schema version the backend's code writes.
  virtual int schema_version() const = 0;
  // SQL on the database behind the store's back; the statements are written to run on both
  // (SQLite and PostgreSQL).
  virtual absl::Status Exec(const std::string& sql) = 0;
  virtual absl::StatusOr<int64_t> QueryInt64(const std::string& sql) = 0;
};

// The test name suffix of a backend parameter: the backend ("sqlite", "postgres").
std::string BackendTestName(const ::testing::TestParamInfo<std::string>& param);

class StoreContractTest : public ::testing::TestWithParam<std::string> {
 protected:
  // Skips the test when the backend cannot run here, else opens store_ (a writer on the fresh
  // database); subclasses call it first and return when IsSkipped() or HasFatalFailure().
  void SetUp() override;
  // A writer (or reader) connection; nullptr after a failed expectation.
  std::unique_ptr<MapStore> OpenStore(bool read_only = false);
  StoreHarness& harness() { return *harness_; }

  std::unique_ptr<MapStore> store_;

 private:
  std::unique_ptr<StoreHarness> harness_;
};

}  // namespace hybridmap::storage::testing

#define INSTANTIATE_STORE_CONTRACT(suite)                                            \
  INSTANTIATE_TEST_SUITE_P(Backends, suite, ::testing::Values("sqlite", "postgres"), \
                           ::hybridmap::storage::testing::BackendTestName)

#endif  // HYBRIDMAP_STORAGE_CONTRACT_STORE_HARNESS_H_
