// Private to storage/postgres/: the transaction helpers of PostgresMapStore and the row helpers
// its .cc files share (postgres_map_store.cc: maps, sessions, scans; pg_versioned_tiles.cc:
// versions, tiles, registrations; pg_hybrid_access.cc: models, hybrid pass, tokens, audit).
#ifndef HYBRIDMAP_STORAGE_POSTGRES_POSTGRES_MAP_STORE_IMPL_H_
#define HYBRIDMAP_STORAGE_POSTGRES_POSTGRES_MAP_STORE_IMPL_H_

#include <memory>
#include <utility>

#include "absl/strings/string_view.h"
#include "storage/postgres/pg.h"
#include "storage/postgres/postgres_map_store.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace pg_internal {

inline const absl::Status& StatusOf(const absl::Status& status) { return status; }
template <typename T>
absl::Status StatusOf(const absl::StatusOr<T>& status) {
  return status.status();
}

// Columns of a maps row, in MapFromRow's order.
inline constexpr absl::string_view kMapColumns =
    "id, name, description, created_ns, registration_method, tile_edge_m, voxel_leaf_m, "
    "history_keep_versions";
MapRecord MapFromRow(const pg::Result& rows, int row);
// Reads 7 columns tx ty tz qx qy qz qw starting at `first`.
core::Pose PoseFromColumns(const pg::Result& rows, int row, int first);
// Appends tx ty tz qx qy qz qw.
void AddPose(pg::Params* params, const core::Pose& pose);

}  // namespace pg_internal

template <typename Body>
auto PostgresMapStore::InWrite(Body&& body) -> decltype(body()) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<pg::Transaction> txn,
                           pg::Transaction::Begin(db_.get(), pg::Transaction::Mode::kWrite));
  auto result = body();
  if (!pg_internal::StatusOf(result).ok()) return result;  // rolls back
  STORAGE_RETURN_IF_ERROR(txn->Commit());
  return result;
}

template <typename Body>
auto PostgresMapStore::InSnapshot(Body&& body) -> decltype(body()) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<pg::Transaction> txn,
                           pg::Transaction::Begin(db_.get(), pg::Transaction::Mode::kSnapshot));
  return body();  // the read-only transaction rolls back: nothing to keep
}

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_POSTGRES_POSTGRES_MAP_STORE_IMPL_H_
