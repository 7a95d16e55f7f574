// The PostgreSQL implementation of the map store (storage/map_store.h), through libpq: the same
// contract as SqliteMapStore (status codes, ordering, copy-on-write versioned tiles, compaction,
// hybrid state, models, tokens, audit), with migrations of its own in storage/postgres/schema/
// (docs/storage.md, "PostgreSQL").
//
// A PostgresMapStore owns exactly one connection and serialises the calls made on it with an
// internal mutex. Every call runs in one transaction: writes in READ COMMITTED, serialised per map
// by a row lock on the map (SELECT ... FOR NO KEY UPDATE), so that several connections, and
// several processes, may write one database; multi-statement reads and ReadSnapshots in one
// REPEATABLE READ READ ONLY transaction (one snapshot).
#ifndef HYBRIDMAP_STORAGE_POSTGRES_POSTGRES_MAP_STORE_H_
#define HYBRIDMAP_STORAGE_POSTGRES_POSTGRES_MAP_STORE_H_

#include <cstddef>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "storage/map_store.h"
#include "storage/store_checks.h"

namespace hybridmap::storage {

namespace pg {
class Connection;
class Result;
}  // namespace pg

// The schema version this code writes and reads (storage/postgres/schema/v<N>.sql; version 1 has
// the semantics of the SQLite schema version 6). A database with a newer version is refused.
inline constexpr int kPostgresSchemaVersion = 2;

struct PostgresOptions {
  // A libpq connection string or URI: "postgres://user@host:5432/db", "host=/run/pg dbname=x".
  std::string conninfo;
  bool read_only = false;  // the session refuses writes (default_transaction_read_only)
};

class PostgresMapStore final : public MapStore {
 public:
  // Connects and (unless read_only) migrates the database to kPostgresSchemaVersion under an
  // advisory lock, so that replicas starting together migrate once. FAILED_PRECONDITION for a
  // database of newer code, or one that has tables but is not a hybridmap one; UNAVAILABLE when the
  // server cannot be reached.
  static absl::StatusOr<std::unique_ptr<PostgresMapStore>> Open(const PostgresOptions& options);
  ~PostgresMapStore() override;

  using MapStore::CreateMap;
  absl::StatusOr<MapRecord> CreateMap(const std::string& name, const std::string& description,
                                      const MapSettings& settings) override;
  absl::Status SetMapSettings(const std::string& map_name, const MapSettings& settings) override;
  absl::StatusOr<std::vector<MapRecord>> ListMaps() override;
  absl::StatusOr<MapRecord> GetMap(const std::string& name) override;
  absl::StatusOr<MapDeletion> DeleteMap(const std::string& map_name) override;
  absl::StatusOr<InsertResult> InsertScan(const ScanRecord& scan) override;
  absl::StatusOr<SessionRecord> GetSession(const std::string& map_name,
                                           const std::string& session_name) override;
  absl::StatusOr<MapStats> GetMapStats(const std::string& map_name) override;
  absl::StatusOr<std::vector<ScanRecord>> ListScans(const std::string& map_name,
                                                    const std::string& session_name,
                                                    bool with_payload) override;
  absl::StatusOr<std::vector<ScanRecord>> ListScansById(const std::string& map_name,
                                                        const std::vector<int64_t>& ids) override;
  // Not PRAGMA integrity_check: "ok" when the schema version is this code's, every table of the
  // schema is there and no row breaks the invariants the schema cannot state (tile parts
  // contiguous with one content hash, at most one current row per part, registrations and
  // versions of the map's own scans); otherwise one line per problem. Page-level checks are
  // PostgreSQL's (data checksums, amcheck), not this.
  absl::StatusOr<std::string> IntegrityCheck() override;
  absl::StatusOr<int> SchemaVersion() override;
  absl::StatusOr<core::Version> CommitVersion(const VersionCommit& commit) override;
  absl::StatusOr<core::Version> LatestVersion(const std::string& map_name) override;
  absl::StatusOr<core::Version> OldestVersion(const std::string& map_name) override;
  absl::StatusOr<std::vector<VersionRecord>> ListVersions(const std::string& map_name) override;
  absl::StatusOr<std::vector<VersionRecord>> ListVersionsAfter(const std::string& map_name,
                                                               core::Version after,
                                                               size_t max_count) override;
  absl::StatusOr<std::vector<TileInfo>> ListTiles(const std::string& map_name, core::Layer layer,
                                                  int lod, core::Version version,
                                                  const std::optional<TileBox>& box) override;
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::string& map_name, const std::vector<core::TileKey>& keys,
      core::Version version) override;
  absl::StatusOr<std::unique_ptr<ReadSnapshot>> BeginRead(const std::string& map_name) override;
  absl::StatusOr<VersionRange> GetVersionRange(const std::string& map_name) override;
  absl::StatusOr<std::pair<MapRecord, VersionRange>> GetMapAndVersions(
      const std::string& map_name) override;
  absl::StatusOr<TileData> GetTile(const std::string& map_name, const core::TileKey& key,
                                   core::Version version) override;
  absl::StatusOr<std::vector<core::TileKey>> ListChangedTiles(const std::string& map_name,
                                                              core::Version version) override;
  absl::StatusOr<std::vector<RegistrationRecord>> GetRegistrations(const std::string& map_name,
                                                                   const std::string& session_name,
                                                                   core::Version version) override;
  absl::StatusOr<RegistrationCounts> GetRegistrationCounts(const std::string& map_name) override;
  absl::StatusOr<CompactionResult> CompactHistory(const std::string& map_name,
                                                  core::Version keep_from_version) override;
  absl::StatusOr<core::Version> ForEachCurrentTile(
      const std::string& map_name, core::Layer layer, int lod,
      const std::function<absl::Status(const TileData&)>& visit) override;
  absl::StatusOr<std::vector<TileData>> ListCurrentTiles(const std::string& map_name,
                                                         core::Layer layer, int lod) override;
  absl::StatusOr<std::vector<int64_t>> ListScansWithoutRegistration(
      const std::string& map_name) override;
  absl::Status PutModel(const std::string& map_name, const ModelRecord& model,
                        bool replace) override;
  absl::StatusOr<std::vector<ModelRecord>> ListModels(const std::string& map_name,
                                                      bool with_mesh) override;
  absl::StatusOr<ModelRecord> GetModel(const std::string& map_name,
                                       const std::string& model_id) override;
  absl::StatusOr<HybridState> GetHybridState(const std::string& map_name) override;
  absl::Status RecordHybridCovered(const std::string& map_name, core::Version source_version,
                                   int64_t rebuild_ns = 0) override;
  absl::StatusOr<core::Version> RequestHybridRebuild(const std::string& map_name) override;
  absl::Status CreateAccessToken(const AccessTokenRecord& token) override;
  absl::StatusOr<AccessTokenRecord> GetAccessToken(const std::string& token_id) override;
  absl::StatusOr<std::vector<AccessTokenRecord>> ListAccessTokens() override;
  absl::Status RevokeAccessToken(const std::string& token_id, int64_t revoked_ns) override;
  absl::Status TouchAccessToken(const std::string& token_id, int64_t used_ns) override;
  absl::StatusOr<int64_t> AppendAudit(const AuditRecord& record, size_t keep_rows) override;
  absl::Status SetAuditOutcome(int64_t id, const std::string& target, int code,
                               const std::string& message) override;
  absl::StatusOr<std::vector<AuditRecord>> ListAudit(int64_t since_ns, size_t max_rows) override;
  // UNIMPLEMENTED: a PostgreSQL database is backed up with its own tools (pg_dump, or
  // pg_basebackup with WAL archiving), not into a file this backend would open.
  absl::Status BackupTo(const std::string& path) override;

 private:
  class Snapshot;
  using VersionBounds = internal::VersionBounds;
  explicit PostgresMapStore(std::unique_ptr<pg::Connection> connection);

  // Runs `body` in one transaction under mu_ (kWrite: committed when body is OK; kSnapshot:
  // REPEATABLE READ READ ONLY, rolled back).
  template <typename Body>
  auto InWrite(Body&& body) -> decltype(body());
  template <typename Body>
  auto InSnapshot(Body&& body) -> decltype(body());

  // `lock`: FOR NO KEY UPDATE (the per-map writer lock until the transaction ends).
  absl::StatusOr<MapRecord> GetMapLocked(const std::string& name, bool lock = false)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<int64_t> SessionIdLocked(const MapRecord& map, const std::string& session_name)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<InsertResult> InsertScanLocked(const ScanRecord& scan)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<int64_t> NewSessionLocked(const MapRecord& map, const ScanRecord& scan,
                                           int64_t now_ns) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<std::vector<SessionRecord>> SessionsLocked(int64_t map_id,
                                                            const std::string& session_name)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status ScanTotalsLocked(MapStats* stats) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  // pg_versioned_tiles.cc
  absl::StatusOr<VersionBounds> VersionBoundsLocked(int64_t map_id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<core::Version> VersionAtLocked(const MapRecord& map, core::Version version)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<RegistrationCounts> RegistrationCountsLocked(int64_t map_id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<CompactionResult> CompactLocked(const MapRecord& map, core::Version keep_from,
                                                 const VersionBounds& bounds)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<core::Version> CommitLocked(const VersionCommit& commit)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status WriteTilesLocked(const MapRecord& map, const VersionCommit& commit,
                                core::Version version, core::Version latest)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<int64_t> CloseTileLocked(int64_t map_id, const core::TileKey& key,
                                          core::Version version) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status InsertTileLocked(int64_t map_id, const TileWrite& tile, core::Version version)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status UpsertRegistrationLocked(int64_t map_id, const ScanRegistration& registration,
                                        core::Version version, int64_t now_ns)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The reads of ReadSnapshot, inside a snapshot transaction, `version` checked against `bounds`.
  absl::StatusOr<std::vector<TileInfo>> ListTilesIn(const MapRecord& map,
                                                    const VersionBounds& bounds, core::Layer layer,
                                                    int lod, core::Version version,
                                                    const std::optional<TileBox>& box)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfosIn(
      const MapRecord& map, const VersionBounds& bounds, const std::vector<core::TileKey>& keys,
      core::Version version) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<TileData> GetTileIn(const MapRecord& map, const VersionBounds& bounds,
                                     const core::TileKey& key, core::Version version)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  // pg_hybrid_access.cc
  absl::Status RecordHybridPassLocked(int64_t map_id, core::Version source_version,
                                      core::Version pass_version, int64_t rebuild_ns,
                                      int64_t now_ns) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status ClearRebuildLocked(int64_t map_id, int64_t rebuild_ns)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<HybridState> HybridStateLocked(int64_t map_id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  absl::Mutex mu_;
  const std::unique_ptr<pg::Connection> db_ ABSL_GUARDED_BY(mu_);
};

// Opens PostgresMapStores on one database: writers, and readers whose sessions refuse writes.
class PostgresBackend final : public MapStoreBackend {
 public:
  explicit PostgresBackend(std::string conninfo) : conninfo_(std::move(conninfo)) {}
  absl::StatusOr<std::unique_ptr<MapStore>> OpenWriter() const override { return Open(false); }
  absl::StatusOr<std::unique_ptr<MapStore>> OpenReader() const override { return Open(true); }
  // "postgres:" and the connection's parameters without a password.
  std::string Describe() const override;

 private:
  absl::StatusOr<std::unique_ptr<MapStore>> Open(bool read_only) const;
  const std::string conninfo_;
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_POSTGRES_POSTGRES_MAP_STORE_H_
