// Private to the storage library: SqliteMapStore::Impl and the helpers its .cc files share.
// sqlite_map_store.cc holds maps, sessions and scans; versioned_tiles.cc holds versions, tiles and
// registration results.
#ifndef HYBRIDMAP_STORAGE_SQLITE_SQLITE_MAP_STORE_IMPL_H_
#define HYBRIDMAP_STORAGE_SQLITE_SQLITE_MAP_STORE_IMPL_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/synchronization/mutex.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/store_checks.h"

namespace hybridmap::storage::internal {

// Reads 7 columns tx ty tz qx qy qz qw starting at `first`.
core::Pose PoseFromColumns(const Statement& row, int first);
// Binds tx ty tz qx qy qz qw to parameters first .. first + 6.
absl::Status BindPose(Statement* statement, int first, const core::Pose& pose);

// Columns of a maps row, in MapFromRow's order.
inline constexpr absl::string_view kMapColumns =
    "id, name, description, created_ns, registration_method, tile_edge_m, voxel_leaf_m, "
    "history_keep_versions";
MapRecord MapFromRow(const Statement& row);

}  // namespace hybridmap::storage::internal

namespace hybridmap::storage {

class SqliteMapStore::Impl {
 public:
  using VersionBounds = internal::VersionBounds;

  Impl(std::unique_ptr<Database> db, SqliteOptions options)
      : options_(std::move(options)), db_(std::move(db)) {}

  absl::StatusOr<MapRecord> CreateMap(const std::string& name, const std::string& description,
                                      const MapSettings& settings);
  absl::Status SetMapSettings(const std::string& map_name, const MapSettings& settings);
  absl::StatusOr<std::vector<MapRecord>> ListMaps();
  absl::StatusOr<MapRecord> GetMap(const std::string& name);
  absl::StatusOr<MapDeletion> DeleteMap(const std::string& map_name);
  absl::StatusOr<InsertResult> InsertScan(const ScanRecord& scan);
  absl::StatusOr<SessionRecord> GetSession(const std::string& map_name,
                                           const std::string& session_name);
  absl::StatusOr<MapStats> GetMapStats(const std::string& map_name);
  absl::StatusOr<std::vector<ScanRecord>> ListScansById(const std::string& map_name,
                                                        const std::vector<int64_t>& ids);
  absl::StatusOr<std::vector<ScanRecord>> ListScans(const std::string& map_name,
                                                    const std::string& session_name,
                                                    bool with_payload);
  absl::StatusOr<std::string> IntegrityCheck();
  absl::StatusOr<std::string> QuickCheck(std::chrono::milliseconds budget);
  absl::StatusOr<int> SchemaVersion();

  // versioned_tiles.cc
  absl::StatusOr<core::Version> CommitVersion(const VersionCommit& commit);
  absl::StatusOr<core::Version> LatestVersion(const std::string& map_name);
  absl::StatusOr<core::Version> OldestVersion(const std::string& map_name);
  absl::StatusOr<std::vector<VersionRecord>> ListVersions(const std::string& map_name);
  absl::StatusOr<std::vector<VersionRecord>> ListVersionsAfter(const std::string& map_name,
                                                               core::Version after,
                                                               size_t max_count);
  absl::StatusOr<std::vector<TileInfo>> ListTiles(const std::string& map_name, core::Layer layer,
                                                  int lod, core::Version version,
                                                  const std::optional<TileBox>& box);
  absl::StatusOr<TileData> GetTile(const std::string& map_name, const core::TileKey& key,
                                   core::Version version);
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::string& map_name, const std::vector<core::TileKey>& keys, core::Version version);
  // SqliteMapStore::BeginRead: takes mu_ and, when it succeeds, returns with mu_ still held and a
  // read transaction open in which the map and its bounds were read; EndRead ends both.
  absl::Status BeginRead(const std::string& map_name, std::unique_ptr<Transaction>* txn,
                         MapRecord* map, VersionBounds* bounds) ABSL_NO_THREAD_SAFETY_ANALYSIS;
  void EndRead(std::unique_ptr<Transaction> txn) ABSL_NO_THREAD_SAFETY_ANALYSIS;
  // Runs read(map, bounds) in a read transaction of its own, between BeginRead and EndRead.
  template <typename Read>
  auto InRead(const std::string& map_name, Read&& read)
      -> decltype(read(std::declval<const MapRecord&>(), std::declval<const VersionBounds&>())) {
    std::unique_ptr<Transaction> txn;
    MapRecord map;
    VersionBounds bounds;
    if (absl::Status s = BeginRead(map_name, &txn, &map, &bounds); !s.ok()) return s;
    auto result = read(map, bounds);
    EndRead(std::move(txn));
    return result;
  }
  // The reads of MapStore::ReadSnapshot, inside its transaction (mu_ held): `version` checked
  // against `bounds`, the snapshot's own.
  absl::StatusOr<std::vector<TileInfo>> ListTilesIn(const MapRecord& map,
                                                    const VersionBounds& bounds, core::Layer layer,
                                                    int lod, core::Version version,
                                                    const std::optional<TileBox>& box);
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfosIn(
      const MapRecord& map, const VersionBounds& bounds, const std::vector<core::TileKey>& keys,
      core::Version version);
  absl::StatusOr<TileData> GetTileIn(const MapRecord& map, const VersionBounds& bounds,
                                     const core::TileKey& key, core::Version version);
  absl::StatusOr<VersionRange> GetVersionRange(const std::string& map_name);
  absl::StatusOr<std::pair<MapRecord, VersionRange>> GetMapAndVersions(const std::string& map_name);
  absl::StatusOr<std::vector<core::TileKey>> ListChangedTiles(const std::string& map_name,
                                                              core::Version version);
  absl::StatusOr<std::vector<RegistrationRecord>> GetRegistrations(const std::string& map_name,
                                                                   const std::string& session_name,
                                                                   core::Version version);
  absl::StatusOr<RegistrationCounts> GetRegistrationCounts(const std::string& map_name);
  absl::StatusOr<CompactionResult> CompactHistory(const std::string& map_name,
                                                  core::Version keep_from_version);
  absl::StatusOr<core::Version> ForEachCurrentTile(
      const std::string& map_name, core::Layer layer, int lod,
      const std::function<absl::Status(const TileData&)>& visit);
  absl::StatusOr<std::vector<int64_t>> ListScansWithoutRegistration(const std::string& map_name);

  // hybrid_store.cc (schema v3)
  absl::Status PutModel(const std::string& map_name, const ModelRecord& model, bool replace);
  absl::StatusOr<std::vector<ModelRecord>> ListModels(const std::string& map_name, bool with_mesh);
  absl::StatusOr<ModelRecord> GetModel(const std::string& map_name, const std::string& model_id);
  absl::StatusOr<HybridState> GetHybridState(const std::string& map_name);
  absl::Status RecordHybridCovered(const std::string& map_name, core::Version source_version,
                                   int64_t rebuild_ns);
  absl::StatusOr<core::Version> RequestHybridRebuild(const std::string& map_name);

  // access_store.cc (schema v5)
  absl::Status CreateAccessToken(const AccessTokenRecord& token);
  absl::StatusOr<AccessTokenRecord> GetAccessToken(const std::string& token_id);
  absl::StatusOr<std::vector<AccessTokenRecord>> ListAccessTokens();
  absl::Status RevokeAccessToken(const std::string& token_id, int64_t revoked_ns);
  absl::Status TouchAccessToken(const std::string& token_id, int64_t used_ns);
  absl::StatusOr<int64_t> AppendAudit(const AuditRecord& record, size_t keep_rows);
  absl::Status SetAuditOutcome(int64_t id, const std::string& target, int code,
                               const std::string& message);
  absl::StatusOr<std::vector<AuditRecord>> ListAudit(int64_t since_ns, size_t max_rows);
  absl::Status BackupTo(const std::string& path) const;

 private:
  absl::StatusOr<MapRecord> GetMapLocked(const std::string& name)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Session id of (map, session); NOT_FOUND when absent.
  absl::StatusOr<int64_t> SessionIdLocked(const MapRecord& map, const std::string& session_name)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<InsertResult> InsertScanLocked(const ScanRecord& scan)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<int64_t> GetOrCreateRobotLocked(const std::string& name, int64_t now_ns)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  // versioned_tiles.cc
  absl::StatusOr<VersionBounds> VersionBoundsLocked(int64_t map_id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // `version` (kLatestVersion: the latest) checked against the map's readable range.
  absl::StatusOr<core::Version> VersionAtLocked(const MapRecord& map, core::Version version)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<RegistrationCounts> RegistrationCountsLocked(int64_t map_id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<CompactionResult> CompactLocked(const MapRecord& map, core::Version keep_from,
                                                 const VersionBounds& bounds)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<core::Version> CommitLocked(const VersionCommit& commit)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Sets valid_to = version on the current rows of `key`; returns how many rows it closed.
  absl::StatusOr<int64_t> CloseTileLocked(int64_t map_id, const core::TileKey& key,
                                          core::Version version) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status InsertTileLocked(int64_t map_id, const TileWrite& tile, core::Version version)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status UpsertRegistrationLocked(int64_t map_id, const ScanRegistration& registration,
                                        core::Version version, int64_t now_ns)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  // hybrid_store.cc: called by CommitLocked inside its transaction.
  absl::Status RecordHybridPassLocked(int64_t map_id, core::Version source_version,
                                      core::Version pass_version, int64_t rebuild_ns,
                                      int64_t now_ns) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status ClearRebuildLocked(int64_t map_id, int64_t rebuild_ns)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<HybridState> HybridStateLocked(int64_t map_id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const SqliteOptions options_;
  absl::Mutex mu_;
  std::unique_ptr<Database> db_ ABSL_GUARDED_BY(mu_);
};

// MapStore::BeginRead's snapshot: holds the Impl's lock and the connection's read transaction
// until destroyed.
class SqliteMapStore::Snapshot final : public MapStore::ReadSnapshot {
 public:
  Snapshot(Impl* impl, std::unique_ptr<Transaction> txn, MapRecord map, VersionRange versions);
  ~Snapshot() override;

  absl::StatusOr<std::vector<TileInfo>> ListTiles(core::Layer layer, int lod, core::Version version,
                                                  const std::optional<TileBox>& box) override;
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::vector<core::TileKey>& keys, core::Version version) override;
  absl::StatusOr<TileData> GetTile(const core::TileKey& key, core::Version version) override;

 private:
  Impl* const impl_;
  std::unique_ptr<Transaction> txn_;
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_SQLITE_SQLITE_MAP_STORE_IMPL_H_
