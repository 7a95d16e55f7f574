// The map store's rules that do not depend on a backend (storage/map_store.h): input validation,
// version resolution, the hybrid pass's bookkeeping and the error messages every backend gives,
// so that SQLite (storage/sqlite/) and PostgreSQL (storage/postgres/) answer a call alike. Private
// to the storage backends.
#ifndef HYBRIDMAP_STORAGE_STORE_CHECKS_H_
#define HYBRIDMAP_STORAGE_STORE_CHECKS_H_

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "storage/map_store.h"

namespace hybridmap::storage::internal {

// A tile part's content_hash is a uint64 kept in the backends' signed 64-bit integer column (two's
// complement).
inline int64_t HashToSql(uint64_t hash) { return static_cast<int64_t>(hash); }
inline uint64_t HashFromSql(int64_t value) { return static_cast<uint64_t>(value); }

// The columns of one tile part row, in the order both backends' row readers take them.
inline constexpr absl::string_view kPartColumns =
    "part, valid_from, codec, codec_version, point_count, content_hash, payload";

int64_t NowNs();
bool IsFinite(const core::Pose& pose);
// Prefixes a status message, keeping its code.
absl::Status Annotate(const absl::Status& status, absl::string_view prefix);

absl::Status MapNotFound(const std::string& map_name);

// The tables holding a map's rows, in the order DeleteMap empties them (referencing rows first:
// registrations and versions name scans, scans name sessions, everything names the map; the map's
// own row last), each with the MapDeletion count it gives (null: none). `column` names the map.
struct MapTable {
  const char* table;
  const char* column;
  uint64_t MapDeletion::*count;
};
inline constexpr MapTable kMapTables[] = {{"scan_registrations", "map_id", nullptr},
                                          {"map_versions", "map_id", &MapDeletion::versions},
                                          {"tiles", "map_id", &MapDeletion::tile_rows},
                                          {"map_models", "map_id", &MapDeletion::models},
                                          {"hybrid_state", "map_id", nullptr},
                                          {"scans", "map_id", &MapDeletion::scans},
                                          {"sessions", "map_id", &MapDeletion::sessions},
                                          {"maps", "id", nullptr}};
absl::Status SessionNotFound(const std::string& map_name, const std::string& session_name);
absl::Status ValidateMapSettings(const MapSettings& settings);
// FAILED_PRECONDITION when `settings` would change the tile geometry of a map with a version.
absl::Status CheckSettingsChange(const MapRecord& map, const MapSettings& settings,
                                 core::Version latest);

// InsertScan's checks before any I/O: names, seq range, finite poses.
absl::Status ValidateScan(const ScanRecord& scan);
// What InsertScan reads of a stored session to check a scan against it.
struct BoundSession {
  std::string robot;
  bool own_odom_frame = false;
  std::string fingerprint;  // empty: none
  std::string owner;        // empty: opened with authentication off
};
// When `scan` may not join its stored session: the session is bound to a robot, keeps the
// odometry frame and the fingerprint of its first scan (FAILED_PRECONDITION), and, once opened
// by a token, takes scans of that token only (PERMISSION_DENIED).
absl::Status CheckSessionBinding(const ScanRecord& scan, const BoundSession& bound);
// INVALID_ARGUMENT when `scan`'s seq is more than kMaxSeqAdvance past `max_seq` (the session's
// last stored seq; 0 for a new session).
absl::Status CheckSeqAdvance(const ScanRecord& scan, int64_t max_seq);
// FAILED_PRECONDITION: `scan`'s seq is below `max_seq`, the session's last stored one.
absl::Status SeqBelowLast(const ScanRecord& scan, int64_t max_seq);

// --- Versions and tiles ---------------------------------------------------------------------

// The versions of a map that reads may use: oldest .. latest.
struct VersionBounds {
  core::Version oldest = 0;
  core::Version latest = 0;
};

bool ParseRegistrationStatus(const std::string& name, RegistrationStatus* status);
// INVALID_ARGUMENT for an unknown layer or an LOD out of range.
absl::Status ValidateKey(const core::TileKey& key);
absl::Status ValidateLayerLod(core::Layer layer, int lod);
// CommitVersion's checks before any I/O (MapStore::CommitVersion's INVALID_ARGUMENT cases).
absl::Status ValidateCommit(const VersionCommit& commit);
// ABORTED when the commit expects another latest version than `latest`.
absl::Status CheckExpectedLatest(const VersionCommit& commit, core::Version latest);
absl::Status RemovedTileMissing(const MapRecord& map, const core::TileKey& key,
                                core::Version latest);
// Resolves kLatestVersion and checks `version` against the readable range.
absl::StatusOr<core::Version> ResolveVersion(const std::string& map_name, core::Version version,
                                             const VersionBounds& bounds);
absl::Status TileNotFound(const MapRecord& map, const core::TileKey& key, core::Version at);
// OUT_OF_RANGE for a compaction target above the latest version (after the no-op case).
absl::Status CheckCompactionTarget(const MapRecord& map, core::Version keep_from,
                                   const VersionBounds& bounds);

// Collects the part rows of one tile, in part order, and checks them when complete.
class TileAssembler {
 public:
  explicit TileAssembler(const core::TileKey& key) { tile_.key = key; }
  // One row: its part index, the version that wrote it and the tile's stored content hash.
  void Add(int64_t part_index, core::Version valid_from, uint64_t content_hash, TilePart part);
  bool empty() const { return tile_.parts.empty(); }
  const core::TileKey& key() const { return tile_.key; }
  // DATA_LOSS when parts are missing or the payloads do not match the stored hash.
  absl::StatusOr<TileData> Finish() &&;

 private:
  TileData tile_;
  bool contiguous_ = true;
};

// --- Schema v3: models and the hybrid pass ----------------------------------------------------

absl::Status ValidateModel(const ModelRecord& model);
absl::Status ModelExists(const std::string& map_name, const std::string& model_id);
absl::Status ModelNotFound(const std::string& map_name, const std::string& model_id);
// The hybrid_version a pass over `source_version` committing `pass_version` leaves, given the
// state `before`; FAILED_PRECONDITION when the pass is stale or commits nothing newer.
absl::StatusOr<core::Version> HybridPassComplete(const HybridState& before,
                                                 core::Version source_version,
                                                 core::Version pass_version);
// RecordHybridCovered's FAILED_PRECONDITION cases.
absl::Status CheckHybridCovered(const std::string& map_name, const HybridState& before,
                                core::Version source_version);
// RequestHybridRebuild: FAILED_PRECONDITION without a version; else the request's time, strictly
// newer than any earlier request (so a pass answering that one does not clear this one).
absl::StatusOr<int64_t> NextRebuildRequestNs(const std::string& map_name,
                                             const HybridState& before);

// --- Schema v5: access tokens -----------------------------------------------------------------

absl::Status ValidateToken(const AccessTokenRecord& token);
absl::Status TokenExists(const std::string& token_id);
absl::Status TokenNotFound(const std::string& token_id);

}  // namespace hybridmap::storage::internal

#endif  // HYBRIDMAP_STORAGE_STORE_CHECKS_H_
