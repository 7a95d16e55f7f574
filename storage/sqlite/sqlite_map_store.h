// The SQLite implementation of the map store (storage/map_store.h): one file per deployment, WAL
// mode, schema in storage/sqlite/schema/ migrations (docs/storage.md). A SqliteMapStore owns
// exactly one connection and serialises the calls made on it with an internal mutex; WAL lets
// readers (read-only connections) run beside the one writer.
#ifndef HYBRIDMAP_STORAGE_SQLITE_SQLITE_MAP_STORE_H_
#define HYBRIDMAP_STORAGE_SQLITE_SQLITE_MAP_STORE_H_

#include <cstddef>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "storage/map_store.h"

namespace hybridmap::storage {

// The schema version this code writes and reads. A database with a newer version is refused.
inline constexpr int kSchemaVersion = 7;

struct SqliteOptions {
  std::string path;
  int busy_timeout_ms = 5000;
  // FULL: a committed scan survives power loss. NORMAL: survives a crash of the process only.
  bool synchronous_full = true;
  bool read_only = false;
};

class Transaction;  // storage/sqlite/sqlite.h

class SqliteMapStore final : public MapStore {
 public:
  // Opens (creating when absent and not read_only) and migrates the database to kSchemaVersion.
  // FAILED_PRECONDITION for a database written by newer code; UNAVAILABLE/INTERNAL for I/O errors.
  static absl::StatusOr<std::unique_ptr<SqliteMapStore>> Open(const SqliteOptions& options);
  ~SqliteMapStore() override;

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
  absl::StatusOr<std::string> IntegrityCheck() override;
  // PRAGMA quick_check, interrupted (sqlite3_progress_handler) once `budget` has passed.
  absl::StatusOr<std::string> QuickCheck(std::chrono::milliseconds budget) override;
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
  absl::Status BackupTo(const std::string& path) override;

 private:
  class Impl;
  class Snapshot;
  explicit SqliteMapStore(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Opens SqliteMapStores on one file: writers with `options`, readers read-only.
class SqliteBackend final : public MapStoreBackend {
 public:
  explicit SqliteBackend(SqliteOptions options) : options_(std::move(options)) {}
  absl::StatusOr<std::unique_ptr<MapStore>> OpenWriter() const override { return Open(false); }
  absl::StatusOr<std::unique_ptr<MapStore>> OpenReader() const override { return Open(true); }
  std::string Describe() const override { return "sqlite:" + options_.path; }
  const SqliteOptions& options() const { return options_; }

 private:
  absl::StatusOr<std::unique_ptr<MapStore>> Open(bool read_only) const;
  const SqliteOptions options_;
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_SQLITE_SQLITE_MAP_STORE_H_
