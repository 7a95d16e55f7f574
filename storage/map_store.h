// The map store's interface and its record types: maps, robots, sessions and the raw scans robots
// uploaded; map versions, copy-on-write tiles and the registration result of every scan; models
// and the hybrid pass's state (docs/storage.md). No backend here: storage/sqlite/ implements it
// (SqliteMapStore), and the engine and the handlers only ever see this interface.
//
// A MapStore is one connection to the deployment's database. Implementations serialise the calls
// made on one MapStore, so it is safe to share, but writers and readers that must not wait on each
// other open a MapStore each (MapStoreBackend). Every call returns absl::Status; nothing here
// aborts on bad data.
#ifndef HYBRIDMAP_STORAGE_MAP_STORE_H_
#define HYBRIDMAP_STORAGE_MAP_STORE_H_

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pose.h"
#include "core/registration_methods.h"
#include "core/tile_key.h"

namespace hybridmap::storage {

// Registration methods a map may use (MapSettings::registration_method): core's one table.
inline constexpr const auto& kRegistrationMethods = core::kRegistrationMethodNames;
bool IsRegistrationMethod(const std::string& method);

// Per-map options, stored with the map. tile_edge_m and voxel_leaf_m are fixed once the map has a
// version (its tiles depend on them); the others may change at any time.
struct MapSettings {
  std::string registration_method =
      core::kDefaultRegistrationMethod;  // one of kRegistrationMethods
  double tile_edge_m = 8.0;              // edge of a tile cube, metres (> 0)
  double voxel_leaf_m = 0.02;            // LOD 0 voxel leaf, metres (> 0)
  // History retention: 0 keeps every version; N > 0 keeps the last N versions (each commit folds
  // older ones as CompactHistory does).
  int64_t history_keep_versions = 0;
};

struct MapRecord {
  int64_t id = 0;
  std::string name;
  std::string description;
  int64_t created_ns = 0;
  MapSettings settings;
};

// One stored scan, as uploaded: the compressed payload is kept byte for byte.
struct ScanRecord {
  int64_t id = 0;  // assigned by InsertScan
  std::string map_name;
  std::string robot_name;
  std::string session_name;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;
  int64_t received_ns = 0;  // server clock; set by InsertScan when 0
  int sensor_kind = 0;      // hybridmap.v1.SensorKind value
  core::Pose odom_pose;     // map ← base (the robot's own frame when own_odom_frame)
  core::Pose extrinsic;     // base ← sensor
  // The session's odometry frame is the robot's own (hybridmap.v1.ScanHeader.own_odom_frame): a
  // property of the session, fixed by its first scan; InsertScan refuses a scan that differs
  // (FAILED_PRECONDITION).
  bool own_odom_frame = false;
  // What the session's recording is (hybridmap.v1.ScanHeader.session_fingerprint); empty: none.
  // Fixed by the session's first scan: InsertScan refuses a scan whose non-empty fingerprint
  // differs from the session's non-empty one (FAILED_PRECONDITION).
  std::string session_fingerprint;
  // Who opened the session: the token id of the call that stored its first scan, with
  // authentication on; empty with it off. InsertScan refuses a scan of a session whose owner is
  // not empty and differs (PERMISSION_DENIED). Not read back into ScanRecord by the List calls.
  std::string session_owner;
  std::string codec;
  std::string codec_version;
  uint32_t point_count = 0;
  int quantization_bits = 0;
  bool has_intensity = false;
  uint32_t payload_crc32 = 0;
  std::string payload;
};

struct InsertResult {
  int64_t scan_id = 0;
  bool duplicate = false;  // (session, seq) was already stored; nothing was written
};

struct SessionRecord {
  std::string session_name;
  std::string robot_name;
  uint64_t scan_count = 0;
  uint64_t last_seq = 0;
  int64_t first_stamp_ns = 0;
  int64_t last_stamp_ns = 0;
  bool own_odom_frame = false;  // ScanRecord::own_odom_frame of its scans
  std::string fingerprint;      // ScanRecord::session_fingerprint of its first scan
  std::string owner;            // ScanRecord::session_owner of its first scan
  // The lowest seq >= 1 not stored: last_seq + 1 without gaps.
  uint64_t first_missing_seq = 1;
};

// How far past a session's last stored seq (0 for a new session) a scan's seq may be: InsertScan
// refuses a larger jump (INVALID_ARGUMENT), so that no client can push a session's last seq
// ahead of what its robot uploads (a resume would then skip what the server never got).
inline constexpr uint64_t kMaxSeqAdvance = 64;

// What MapStore::DeleteMap removed.
struct MapDeletion {
  uint64_t sessions = 0;
  uint64_t scans = 0;
  uint64_t versions = 0;
  uint64_t tile_rows = 0;  // every kept row of every layer, LOD and version
  uint64_t models = 0;
};

struct MapStats {
  MapRecord map;
  uint64_t scans = 0;
  uint64_t robots = 0;
  uint64_t sessions = 0;
  uint64_t payload_bytes = 0;
  uint64_t points = 0;
  std::vector<std::string> robot_names;     // sorted
  std::vector<SessionRecord> session_list;  // sorted by name
  // Versions and registration results (same snapshot as the figures above).
  core::Version latest_version = 0;  // 0 = nothing committed yet
  core::Version oldest_version = 0;  // oldest version still readable
  uint64_t registered = 0;
  uint64_t unregistered = 0;
  uint64_t pending = 0;  // scans with no result yet (no row, or status pending)
};

// ---------------------------------------------------------------------------------------------
// Versions and tiles

// Reads at this "version" read the latest committed one.
inline constexpr core::Version kLatestVersion = -1;
// Tile payloads are meant to stay under kTargetTilePartBytes (the caller splits denser tiles into
// parts); a part above kMaxTilePartBytes or a tile of more than kMaxTileParts is refused.
inline constexpr size_t kTargetTilePartBytes = 256 * 1024;
inline constexpr size_t kMaxTilePartBytes = 1024 * 1024;
inline constexpr size_t kMaxTileParts = 4096;

// One stored blob of a tile; every blob carries its codec and codec version.
struct TilePart {
  std::string codec;          // e.g. "draco"
  std::string codec_version;  // e.g. "1.5.5"
  uint32_t point_count = 0;
  std::string payload;
};

// A tile as written by a commit: all its parts, in order (at least one).
struct TileWrite {
  core::TileKey key;
  std::vector<TilePart> parts;
};

enum class RegistrationStatus : uint8_t { kPending = 0, kRegistered = 1, kUnregistered = 2 };
const char* RegistrationStatusName(RegistrationStatus status);  // "registered", ...

// The result of registering one scan, as written by CommitVersion.
struct ScanRegistration {
  int64_t scan_id = 0;  // ScanRecord::id; must belong to the commit's map
  RegistrationStatus status = RegistrationStatus::kRegistered;
  std::string reason;    // why unregistered (empty when registered)
  core::Pose guess;      // initial guess map ← base
  core::Pose corrected;  // result map ← base (the guess when unregistered)
  double fitness = 0.0;  // the registration's own figure (finite)
  int iterations = 0;
  int64_t registered_ns = 0;  // server clock; now when 0
};

// Everything one commit changes; CommitVersion applies it in one transaction.
struct VersionCommit {
  std::string map_name;
  std::string cause;       // e.g. "scan 17 registered"
  int64_t scan_id = 0;     // the scan that caused the commit; 0 = none
  int64_t created_ns = 0;  // now when 0
  // When not kLatestVersion, the commit is refused (ABORTED, nothing written) unless the map's
  // latest version is this one: guards against a second writer.
  core::Version expected_latest = kLatestVersion;
  std::vector<TileWrite> put_tiles;             // new or replaced tiles (each key at most once)
  std::vector<core::TileKey> remove_tiles;      // tiles that must exist and are removed
  std::vector<ScanRegistration> registrations;  // upserted; version = the new version
  // Schema v3: set (> 0) by the hybrid pass to the version whose points it computed the hybrid
  // layers from; recorded in hybrid_state in the same transaction (see GetHybridState).
  core::Version hybrid_source_version = 0;
  // Schema v4: with hybrid_source_version, the rebuild request (HybridState::rebuild_requested_ns
  // read when the pass started) this full pass answers; cleared in the same transaction unless a
  // newer request was recorded meanwhile. 0: none.
  int64_t hybrid_rebuild_ns = 0;
};

struct VersionRecord {
  core::Version version = 0;
  std::string cause;
  int64_t created_ns = 0;
  int64_t scan_id = 0;  // 0 = none
  uint64_t tiles_put = 0;
  uint64_t tiles_removed = 0;
};

// Inclusive ranges of tile indices.
struct TileBox {
  int32_t min_ix = INT32_MIN, min_iy = INT32_MIN, min_iz = INT32_MIN;
  int32_t max_ix = INT32_MAX, max_iy = INT32_MAX, max_iz = INT32_MAX;
};

// A tile at a version, without payloads.
struct TileInfo {
  core::TileKey key;
  core::Version written_in = 0;  // the version that wrote this content
  uint32_t part_count = 0;
  uint64_t payload_bytes = 0;  // all parts
  uint64_t point_count = 0;    // all parts
  uint64_t content_hash = 0;   // TileContentHash of the parts
};

// A tile at a version, with its parts in order.
struct TileData {
  core::TileKey key;
  core::Version written_in = 0;
  uint64_t content_hash = 0;
  std::vector<TilePart> parts;
};

// FNV-1a 64 over the parts' payloads concatenated in part order (core/content_hash.h).
uint64_t TileContentHash(const std::vector<TilePart>& parts);

// A scan's registration result with the scan's identity, for trajectories.
struct RegistrationRecord {
  int64_t scan_id = 0;
  std::string session_name;
  std::string robot_name;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;  // the upload's time stamp
  RegistrationStatus status = RegistrationStatus::kPending;
  std::string reason;
  core::Pose guess;
  core::Pose corrected;
  double fitness = 0.0;
  int iterations = 0;
  core::Version version = 0;  // the version that contains the scan
  int64_t registered_ns = 0;
};

struct RegistrationCounts {
  uint64_t registered = 0;
  uint64_t unregistered = 0;
  uint64_t pending = 0;
};

// The versions of a map that reads may use, read in one snapshot.
struct VersionRange {
  core::Version oldest = 0;  // oldest readable version (0 until compaction)
  core::Version latest = 0;  // latest committed version (0 = nothing committed)
};

struct CompactionResult {
  core::Version oldest_version = 0;  // oldest readable version afterwards
  uint64_t tile_rows_deleted = 0;
  uint64_t versions_deleted = 0;
};

// ---------------------------------------------------------------------------------------------
// Schema v3: per-map uploaded library models and the hybrid pass (storage/hybrid_store.cc)

inline constexpr size_t kMaxModelMeshBytes = 16 << 20;  // a stored model's mesh, at most

// A model an operator added to a map's library.
struct ModelRecord {
  std::string model_id;    // unique per map, 1..64 bytes
  std::string class_name;  // 1..64 bytes
  std::string mesh_format = "ply";
  uint32_t vertices = 0;
  uint32_t triangles = 0;
  Eigen::Vector3d size_m = Eigen::Vector3d::Zero();  // model-frame extent (w, d, h)
  int64_t uploaded_ns = 0;                           // now when 0
  std::string mesh;  // the file as uploaded (empty in listings without meshes)
  uint64_t mesh_bytes = 0;
};

// Where the hybrid pass of a map stands.
struct HybridState {
  core::Version source_version = 0;  // points version of the newest hybrid layers (0: no pass)
  core::Version pass_version = 0;    // the version the last committing pass made (0: none)
  uint64_t passes = 0;               // commits made by the pass
  int64_t updated_ns = 0;
  core::Version latest_version = 0;  // the map's latest version, same snapshot
  // The newest version whose hybrid layers cover every point registered up to it: the pass's
  // commit when nothing was registered while it ran, or the source version when the pass found
  // no point tile changed. Equals latest_version when the pass for the latest version is done.
  core::Version hybrid_version = 0;
  // Schema v4: when a full rebuild was requested (RequestHybridRebuild; 0: none pending). While
  // one is pending the layers are not current, whatever hybrid_version says.
  int64_t rebuild_requested_ns = 0;
  bool current() const {
    return latest_version > 0 && hybrid_version == latest_version && rebuild_requested_ns == 0;
  }
};

// ---------------------------------------------------------------------------------------------
// Schema v5: access tokens and the audit trail (storage/sqlite/access_store.cc,
// docs/security.md). The store keeps what the service decides with; it decides nothing itself.

// One bearer token. Only a hash of its secret is kept; the token is shown once, when made.
struct AccessTokenRecord {
  std::string token_id;           // public half, unique; 1..64 bytes
  std::string secret_sha256;      // 32 bytes: SHA-256 of the secret half
  std::string role;               // "robot", "operator" or "admin"
  std::string robot_id;           // role robot: the robot id it may upload as
  std::vector<std::string> maps;  // the maps it may use; empty: every map
  std::string created_by;         // token id of the identity that made it
  int64_t created_ns = 0;         // now when 0
  int64_t expires_ns = 0;         // 0: never
  int64_t revoked_ns = 0;         // 0: not revoked
  int64_t last_used_ns = 0;       // 0: never used
};

// One row of the audit trail: an admin action or a refused call.
struct AuditRecord {
  int64_t id = 0;         // assigned by AppendAudit, increasing
  int64_t at_ns = 0;      // now when 0
  std::string principal;  // token id; "" for a call without a valid token
  std::string method;     // full gRPC method name
  std::string target;     // what the call was about (map, robot, token), as given
  std::string peer;       // the caller's address
  int code = 0;           // gRPC status code of the answer
  std::string message;
};

class MapStore {
 public:
  class ReadSnapshot;

  virtual ~MapStore() = default;
  MapStore(const MapStore&) = delete;
  MapStore& operator=(const MapStore&) = delete;

  // ALREADY_EXISTS when taken. The first form uses the default MapSettings.
  absl::StatusOr<MapRecord> CreateMap(const std::string& name, const std::string& description) {
    return CreateMap(name, description, MapSettings());
  }
  // INVALID_ARGUMENT for an unknown method, a non-positive size or a negative retention.
  virtual absl::StatusOr<MapRecord> CreateMap(const std::string& name,
                                              const std::string& description,
                                              const MapSettings& settings) = 0;
  // Replaces the settings. FAILED_PRECONDITION when tile_edge_m or voxel_leaf_m would change on
  // a map that has a version. Lowering history_keep_versions folds history at the next commit.
  virtual absl::Status SetMapSettings(const std::string& map_name, const MapSettings& settings) = 0;
  virtual absl::StatusOr<std::vector<MapRecord>> ListMaps() = 0;
  // NOT_FOUND for an unknown map.
  virtual absl::StatusOr<MapRecord> GetMap(const std::string& name) = 0;
  // Deletes the map and everything of it — its sessions, scans, versions, tiles, registration
  // results, uploaded models and hybrid state — in one transaction: on any error nothing is
  // deleted. Robots stay (they are the deployment's, not a map's), and so do tokens naming the
  // map. Every other map is untouched. A map of the same name made afterwards is a new, empty
  // map. NOT_FOUND: unknown map. The file does not shrink (freed pages are reused).
  virtual absl::StatusOr<MapDeletion> DeleteMap(const std::string& map_name) = 0;

  // Stores one scan in one transaction; returns only after the commit. Creates robot and session
  // on first use. NOT_FOUND: unknown map. FAILED_PRECONDITION: session bound to another robot or
  // fingerprint, or seq below the session's last stored seq. PERMISSION_DENIED: the session's owner
  // is another. INVALID_ARGUMENT: seq more than kMaxSeqAdvance past the session's last one. An
  // already stored (session, seq) is not an error: returns its id with duplicate = true and writes
  // nothing.
  virtual absl::StatusOr<InsertResult> InsertScan(const ScanRecord& scan) = 0;

  // NOT_FOUND for an unknown map or session.
  virtual absl::StatusOr<SessionRecord> GetSession(const std::string& map_name,
                                                   const std::string& session_name) = 0;
  virtual absl::StatusOr<MapStats> GetMapStats(const std::string& map_name) = 0;
  // Scans of a map (all sessions when session_name is empty), ordered by id. With
  // with_payload = false the payload field is left empty.
  virtual absl::StatusOr<std::vector<ScanRecord>> ListScans(const std::string& map_name,
                                                            const std::string& session_name,
                                                            bool with_payload) = 0;
  // The scans of `map_name` with these ids, with payloads, in the order of `ids`; ids that are
  // not scans of the map are skipped. NOT_FOUND: unknown map.
  virtual absl::StatusOr<std::vector<ScanRecord>> ListScansById(
      const std::string& map_name, const std::vector<int64_t>& ids) = 0;
  // `PRAGMA integrity_check`: "ok" when the file is sound.
  virtual absl::StatusOr<std::string> IntegrityCheck() = 0;
  // A cheaper check for start-up (SQLite: `PRAGMA quick_check`, which skips index contents):
  // "ok" when sound, else what is wrong. DEADLINE_EXCEEDED when it did not finish within
  // `budget` (then nothing is known). The default runs IntegrityCheck.
  virtual absl::StatusOr<std::string> QuickCheck(std::chrono::milliseconds budget) {
    (void)budget;
    return IntegrityCheck();
  }
  // Schema version stored in the file.
  virtual absl::StatusOr<int> SchemaVersion() = 0;

  // --- Versions, tiles, registrations (schema v2) ---------------------------------------------
  // Reads at a version take `version` = kLatestVersion for the latest one and run in one read
  // snapshot. OUT_OF_RANGE when version > latest or version < the oldest kept version (after
  // compaction); version 0 (the empty map) is readable until compaction folds it.

  // Commits version v = latest + 1 in one IMMEDIATE transaction: the version row; every current
  // row of each key in put_tiles and remove_tiles gets valid_to = v; put_tiles' parts are inserted
  // valid from v; registrations are upserted with version v; history beyond the map's retention
  // is folded. Returns v once committed; on any error nothing is written. NOT_FOUND: unknown map.
  // INVALID_ARGUMENT: empty cause, bad key (layer, lod), a tile with no parts / too many / a part
  // above kMaxTilePartBytes / empty codec, a key twice, non-finite pose or fitness.
  // FAILED_PRECONDITION: a removed tile that is not current, a registration of a scan of another
  // map or of no scan. ABORTED: expected_latest does not match. Cost: O(tiles + registrations)
  // indexed statements, prepared once.
  virtual absl::StatusOr<core::Version> CommitVersion(const VersionCommit& commit) = 0;
  // 0 when nothing was committed. NOT_FOUND: unknown map.
  virtual absl::StatusOr<core::Version> LatestVersion(const std::string& map_name) = 0;
  // Oldest readable version (0 until compaction).
  virtual absl::StatusOr<core::Version> OldestVersion(const std::string& map_name) = 0;
  // Kept versions, ascending.
  virtual absl::StatusOr<std::vector<VersionRecord>> ListVersions(const std::string& map_name) = 0;
  // Kept versions above `after`, ascending, at most `max_count` (for watchers).
  virtual absl::StatusOr<std::vector<VersionRecord>> ListVersionsAfter(const std::string& map_name,
                                                                       core::Version after,
                                                                       size_t max_count) = 0;
  // Tiles of (layer, lod) visible at `version`, optionally within `box`, ordered by (ix, iy, iz).
  // INVALID_ARGUMENT: bad layer or lod.
  virtual absl::StatusOr<std::vector<TileInfo>> ListTiles(
      const std::string& map_name, core::Layer layer, int lod, core::Version version,
      const std::optional<TileBox>& box = {}) = 0;
  // The tiles `keys` at `version`, without payloads, in one read snapshot: element i describes
  // keys[i], or is empty when that tile does not exist at `version`. INVALID_ARGUMENT: bad key.
  virtual absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::string& map_name, const std::vector<core::TileKey>& keys,
      core::Version version) = 0;
  // Begins one read transaction on this store's connection for `map_name`: the reads made
  // through the ReadSnapshot (see below) all see the same committed state, and the map's record
  // and version range are read once, here, not once per read. NOT_FOUND: unknown map.
  virtual absl::StatusOr<std::unique_ptr<ReadSnapshot>> BeginRead(const std::string& map_name) = 0;
  // Oldest and latest version in one snapshot. NOT_FOUND: unknown map.
  virtual absl::StatusOr<VersionRange> GetVersionRange(const std::string& map_name) = 0;
  // The map's record and version range in one snapshot (one transaction). NOT_FOUND.
  virtual absl::StatusOr<std::pair<MapRecord, VersionRange>> GetMapAndVersions(
      const std::string& map_name) = 0;
  // NOT_FOUND when the tile does not exist at `version`; DATA_LOSS when its parts are not
  // contiguous or do not match the stored hash.
  virtual absl::StatusOr<TileData> GetTile(const std::string& map_name, const core::TileKey& key,
                                           core::Version version) = 0;
  // Keys whose content changed in `version` (put or removed), sorted. For watchers.
  virtual absl::StatusOr<std::vector<core::TileKey>> ListChangedTiles(const std::string& map_name,
                                                                      core::Version version) = 0;
  // Registration results of the scans contained at `version` (result version <= version), all
  // sessions when session_name is empty, ordered by session name then seq. A scan's latest
  // result is the one returned. NOT_FOUND: unknown map or session.
  virtual absl::StatusOr<std::vector<RegistrationRecord>> GetRegistrations(
      const std::string& map_name, const std::string& session_name, core::Version version) = 0;
  virtual absl::StatusOr<RegistrationCounts> GetRegistrationCounts(const std::string& map_name) = 0;
  // Folds every version below keep_from_version into it: deletes the tile rows no read at or
  // after it can see (valid_to <= keep_from) and the version rows below it, and records it as the
  // oldest kept version. Reads at/after it are unchanged. A keep_from at or below the oldest kept
  // version is a no-op. OUT_OF_RANGE: keep_from > latest. The file does not shrink (freed pages
  // are reused; VACUUM to shrink).
  virtual absl::StatusOr<CompactionResult> CompactHistory(const std::string& map_name,
                                                          core::Version keep_from_version) = 0;

  // Start-up of the mapping worker. Calls `visit` for every current tile of (layer, lod), with
  // payloads, in (ix, iy, iz) order, inside one read snapshot; returns the version read. The
  // callback must not call this MapStore (its lock is held); a non-OK status from it stops the
  // walk and is returned.
  virtual absl::StatusOr<core::Version> ForEachCurrentTile(
      const std::string& map_name, core::Layer layer, int lod,
      const std::function<absl::Status(const TileData&)>& visit) = 0;
  // The same, collected (the whole layer in memory).
  virtual absl::StatusOr<std::vector<TileData>> ListCurrentTiles(const std::string& map_name,
                                                                 core::Layer layer, int lod) = 0;
  // Ids of the map's scans with no result yet (no row or status pending), ascending.
  virtual absl::StatusOr<std::vector<int64_t>> ListScansWithoutRegistration(
      const std::string& map_name) = 0;

  // --- Schema v3: uploaded models, hybrid pass (storage/hybrid_store.cc) ----------------------
  // Stores a model in the map's library. INVALID_ARGUMENT: bad id/class length, empty mesh or
  // counts, non-finite size, format other than "ply". RESOURCE_EXHAUSTED: mesh above
  // kMaxModelMeshBytes. ALREADY_EXISTS: the id is taken and replace is false. NOT_FOUND: map.
  virtual absl::Status PutModel(const std::string& map_name, const ModelRecord& model,
                                bool replace) = 0;
  // The map's models ordered by id; meshes only with with_mesh.
  virtual absl::StatusOr<std::vector<ModelRecord>> ListModels(const std::string& map_name,
                                                              bool with_mesh) = 0;
  // NOT_FOUND: unknown map or model.
  virtual absl::StatusOr<ModelRecord> GetModel(const std::string& map_name,
                                               const std::string& model_id) = 0;
  // NOT_FOUND: unknown map. A map without a pass has everything 0.
  virtual absl::StatusOr<HybridState> GetHybridState(const std::string& map_name) = 0;
  // The pass found nothing to do for `source_version` (no point tile changed since the last
  // pass): records it as covered without a commit. FAILED_PRECONDITION when source_version is
  // below the recorded one or above the latest version.
  // `rebuild_ns`: as VersionCommit::hybrid_rebuild_ns.
  virtual absl::Status RecordHybridCovered(const std::string& map_name,
                                           core::Version source_version,
                                           int64_t rebuild_ns = 0) = 0;
  // Records a request for one full hybrid pass over the latest version (Admin.RebuildHybrid) and
  // returns that version. NOT_FOUND: unknown map; FAILED_PRECONDITION: no version yet.
  virtual absl::StatusOr<core::Version> RequestHybridRebuild(const std::string& map_name) = 0;

  // --- Schema v5: access tokens and the audit trail (storage/sqlite/access_store.cc) --------
  // INVALID_ARGUMENT: empty or over-long id, a hash that is not 32 bytes, an unknown role.
  // ALREADY_EXISTS: the id is taken.
  virtual absl::Status CreateAccessToken(const AccessTokenRecord& token) = 0;
  // NOT_FOUND for an unknown id.
  virtual absl::StatusOr<AccessTokenRecord> GetAccessToken(const std::string& token_id) = 0;
  // Every token (revoked and expired ones too), ordered by creation time.
  virtual absl::StatusOr<std::vector<AccessTokenRecord>> ListAccessTokens() = 0;
  // Marks the token revoked at `revoked_ns`; revoking again keeps the first time. NOT_FOUND.
  virtual absl::Status RevokeAccessToken(const std::string& token_id, int64_t revoked_ns) = 0;
  // Records a use at `used_ns` (kept when later than the stored one). NOT_FOUND.
  virtual absl::Status TouchAccessToken(const std::string& token_id, int64_t used_ns) = 0;
  // Appends one row and drops the oldest beyond `keep_rows` (>= 1), in one transaction; returns
  // the row's id once committed.
  virtual absl::StatusOr<int64_t> AppendAudit(const AuditRecord& record, size_t keep_rows) = 0;
  // Sets the target, code and message of row `id` (an admin action's row, appended before the
  // action, gets its outcome). NOT_FOUND when there is no such row (dropped beyond keep_rows).
  virtual absl::Status SetAuditOutcome(int64_t id, const std::string& target, int code,
                                       const std::string& message) = 0;
  // Writes a consistent copy of the whole database (every map) to `path`, a new file that this
  // backend opens as a database, while other connections go on writing. ALREADY_EXISTS when
  // `path` exists; INTERNAL / UNAVAILABLE for I/O errors (a partial file is removed).
  virtual absl::Status BackupTo(const std::string& path) = 0;
  // Rows at or after `since_ns`, oldest first, at most `max_rows` (the newest ones when more).
  virtual absl::StatusOr<std::vector<AuditRecord>> ListAudit(int64_t since_ns, size_t max_rows) = 0;

 protected:
  MapStore() = default;
};

// One read transaction of a map (MapStore::BeginRead). The map's record and version range are
// those of the snapshot; the reads below are those of MapStore with the same name and contract
// (`version` = kLatestVersion for the snapshot's latest, OUT_OF_RANGE outside its range), without
// re-reading the map or its versions and all in the same snapshot: however many commits or
// compactions land meanwhile, they see none of them.
//
// An implementation may hold a lock and a read transaction until it is destroyed (SQLite's does:
// the MapStore's lock and the connection's read transaction): keep it short (not across network
// writes: it blocks the connection's other users and keeps the WAL from being checkpointed past its
// snapshot), make no other call on that MapStore while it lives (the call would wait for it: a
// deadlock on the same thread), and destroy it on the thread that began it, before the MapStore.
class MapStore::ReadSnapshot {
 public:
  virtual ~ReadSnapshot() = default;
  ReadSnapshot(const ReadSnapshot&) = delete;
  ReadSnapshot& operator=(const ReadSnapshot&) = delete;

  const MapRecord& map() const { return map_; }
  const VersionRange& versions() const { return versions_; }

  virtual absl::StatusOr<std::vector<TileInfo>> ListTiles(
      core::Layer layer, int lod, core::Version version,
      const std::optional<TileBox>& box = {}) = 0;
  virtual absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::vector<core::TileKey>& keys, core::Version version) = 0;
  virtual absl::StatusOr<TileData> GetTile(const core::TileKey& key, core::Version version) = 0;

 protected:
  ReadSnapshot(MapRecord map, VersionRange versions) : map_(std::move(map)), versions_(versions) {}

 private:
  const MapRecord map_;
  const VersionRange versions_;
};

// Where a deployment's maps live: opens connections (MapStores) to one database. The engine
// opens one writer per map, one for the hybrid pass and a pool of readers through it, so it never
// names a backend. Thread-safe.
class MapStoreBackend {
 public:
  virtual ~MapStoreBackend() = default;
  // A read-write connection: creates and migrates the database when needed.
  virtual absl::StatusOr<std::unique_ptr<MapStore>> OpenWriter() const = 0;
  // A read-only connection (queries); fails when the database does not exist.
  virtual absl::StatusOr<std::unique_ptr<MapStore>> OpenReader() const = 0;
  // For logs and errors, e.g. "sqlite:/var/lib/hybridmap/map.sqlite".
  virtual std::string Describe() const = 0;
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_MAP_STORE_H_
