// The C++ client of a hybridmapd server: admin calls and session state, as plain structs.
//
// Every call carries a deadline (ClientOptions::deadline, default kDefaultDeadline) and returns
// the server's status translated to absl::Status (same code, the server's message). Calls do not
// retry; ScanUploader does that for uploads. Answers that can exceed one gRPC message (4 MiB: tile
// lists, diffs, grids, trajectories, region summaries, watch events) are read through their
// streamed forms and returned whole (query.proto, "Message size"); against a server without those
// forms the unary RPC is used (what fits one message still works).
//
// Thread safety: a Client may be used from several threads at once (gRPC stubs are thread-safe).
#ifndef HYBRIDMAP_CLIENT_CLIENT_H_
#define HYBRIDMAP_CLIENT_CLIENT_H_

#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/draco_codec.h"
#include "core/pose.h"
#include "core/tile_key.h"

namespace grpc {
class Channel;
class ClientContext;
}  // namespace grpc

namespace hybridmap::client {

// Deadline of every unary call.
inline constexpr std::chrono::milliseconds kDefaultDeadline{10'000};
// Where the CLI connects when neither --server nor $HYBRIDMAP_SERVER says otherwise.
inline constexpr char kDefaultServerAddress[] = "127.0.0.1:50051";
inline constexpr char kServerAddressEnvVar[] = "HYBRIDMAP_SERVER";

// $HYBRIDMAP_SERVER when set and non-empty, else kDefaultServerAddress.
std::string DefaultServerAddress();

// A channel to `address` ("host:port") with the token and TLS of the environment
// (client/connection.h: $HYBRIDMAP_TOKEN, $HYBRIDMAP_TLS_CA, ...; none set: plaintext, no token).
// Connects lazily. Unreadable TLS files give a channel whose calls all fail, never plaintext.
std::shared_ptr<grpc::Channel> CreateChannel(const std::string& address);

struct MapSummary {
  std::string map_id;
  std::string description;
  int64_t created_ns = 0;  // server clock, ns since the Unix epoch
};

struct SessionInfo {
  std::string session_id;
  std::string robot_id;
  uint64_t scan_count = 0;
  uint64_t last_seq = 0;
  int64_t first_stamp_ns = 0;
  int64_t last_stamp_ns = 0;
};

// Per-map settings of CreateMap (admin.proto). Empty / 0: the server's default.
struct MapSettings {
  std::string registration_method;    // "ndt" (default), "icp" or "gicp"
  double tile_edge_m = 0.0;           // 1..64 m; 0: default 8 m
  double voxel_leaf_m = 0.0;          // 0.005..0.5 m; 0: default 0.02 m
  int64_t history_keep_versions = 0;  // 0: keep every version; N: the last N
};

// What CompactMap did.
struct CompactionResult {
  int64_t oldest_version = 0;  // oldest readable version afterwards
  uint64_t versions_deleted = 0;
  uint64_t tile_rows_deleted = 0;
};

// One kept version of a map (admin.proto VersionInfo).
struct VersionInfo {
  int64_t version = 0;
  std::string cause;
  int64_t created_ns = 0;
  uint64_t tiles_put = 0;
  uint64_t tiles_removed = 0;
};

// Tiles of one layer and LOD at the latest version (admin.proto LayerInfo).
struct LayerInfo {
  std::string layer;
  uint32_t lod = 0;
  uint64_t tiles = 0;
  uint64_t bytes = 0;
  uint64_t points = 0;
};

struct MapInfo {
  MapSummary summary;
  uint64_t scans = 0;
  uint64_t robots = 0;
  uint64_t sessions = 0;
  uint64_t bytes = 0;  // stored compressed payload bytes
  uint64_t points = 0;
  std::vector<std::string> robot_ids;
  std::vector<SessionInfo> session_infos;
  int64_t version = 0;  // latest committed version (0: nothing registered yet)
  int64_t oldest_version = 0;
  uint64_t registered = 0;  // registered + unregistered + pending = scans
  uint64_t unregistered = 0;
  uint64_t pending = 0;
  std::string registration_method;
  double tile_edge_m = 0.0;
  double voxel_leaf_m = 0.0;
  // Content at `version`: kept versions newest first (at most 1000; versions_omitted more),
  // tiles per layer and LOD, bounds of the points tiles (min > max when empty), totals.
  std::vector<VersionInfo> versions;
  uint64_t versions_omitted = 0;
  std::vector<LayerInfo> layers;
  Eigen::Vector3d bounds_min = Eigen::Vector3d::Constant(1.0);
  Eigen::Vector3d bounds_max = Eigen::Vector3d::Constant(-1.0);
  bool bounds_empty() const { return (bounds_min.array() > bounds_max.array()).any(); }
  uint64_t tiles = 0;
  uint64_t tile_bytes = 0;
  // The hybrid pass (admin.proto): newest version whose hybrid layers cover every registered
  // point up to it (== version when the pass for the latest version is done; 0: no pass yet).
  int64_t hybrid_version = 0;
  int64_t hybrid_source_version = 0;
  uint64_t hybrid_passes = 0;
  bool hybrid_rebuild_pending = false;  // a requested full rebuild is not done yet
  uint64_t models = 0;                  // built-in + uploaded
  // The hybrid layers are done for the latest version (and no rebuild is pending).
  bool hybrid_current() const {
    return version > 0 && hybrid_version == version && !hybrid_rebuild_pending;
  }
};

// A model of a map's library (admin.proto ModelInfo).
struct ModelInfo {
  std::string model_id;
  std::string class_name;
  Eigen::Vector3d size_m = Eigen::Vector3d::Zero();
  uint32_t vertices = 0;
  uint32_t triangles = 0;
  bool uploaded = false;  // false: built in
  int64_t uploaded_ns = 0;
  uint64_t mesh_bytes = 0;
};

// A model of a map's library with its mesh file (query.proto Model).
struct ModelMesh {
  std::string model_id;
  std::string class_name;
  std::string mesh_format;  // "ply"
  std::string mesh;         // the mesh file: the library's PLY, or an upload as uploaded
  Eigen::Vector3d size_m = Eigen::Vector3d::Zero();  // model-frame extent (w, d, h)
  bool uploaded = false;
};

// What produced a scan (types.proto SensorKind). kLidar2dPlanar: a fixed horizontal 2D scanner
// beside the 3D sensor, the robot's pose source (registered in the plane; no map points).
enum class SensorKind {
  kUnspecified,
  kLidar2dRotating,
  kTofCamera,
  kLidar3d,
  kDepthCamera,
  kLidar2dPlanar
};

// What the server has done with a scan (ingest.proto ScanState).
// kHeld: stored, not merged until the server localises its session (ScanHeader.own_odom_frame).
enum class ScanState { kUnspecified, kReceived, kRegistered, kUnregistered, kHeld };
const char* ScanStateName(ScanState state);  // "received", "registered", ...

// How well a scan matched the map (ingest.proto RegistrationQuality).
struct RegistrationQuality {
  double fitness_rmse_m = 0.0;
  double inlier_ratio = 0.0;
  int iterations = 0;
  bool converged = false;
  double correction_m = 0.0;  // from the guess (odometry ∘ extrinsic)
  double correction_rad = 0.0;
};

// --- Query (query.proto) -----------------------------------------------------------------------

// Axis-aligned box in the map frame, metres; min <= max, finite.
struct BoundingBox {
  Eigen::Vector3d min = Eigen::Vector3d::Zero();
  Eigen::Vector3d max = Eigen::Vector3d::Zero();
};

struct TileQuery {
  std::string map_id;
  std::optional<BoundingBox> bbox;  // absent: the whole map
  core::Layer layer = core::Layer::kPoints;
  int lod = 0;          // 0..core::kLodCount-1
  int64_t version = 0;  // 0: latest
};

struct TileInfo {
  core::TileKey key;
  int64_t written_in_version = 0;
  uint32_t parts = 0;
  uint64_t bytes = 0;  // encoded payload bytes over all parts
  uint64_t point_count = 0;
  uint64_t content_hash = 0;  // FNV-1a 64 over the parts' payloads in order
};

struct TileList {
  std::string map_id;
  int64_t version = 0;  // the version the answer was computed at (0 asked = latest, resolved)
  double tile_edge_m = 0.0;
  double voxel_leaf_m = 0.0;  // LOD 0; LOD l: voxel_leaf_m · 4^l
  std::vector<TileInfo> tiles;
};

// One part of a tile: an independent Draco point cloud in the map frame (core::DecodeDraco).
struct TilePartData {
  std::string codec;
  std::string codec_version;
  uint32_t point_count = 0;
  std::string data;
};

struct Tile {
  core::TileKey key;
  int64_t version = 0;
  int64_t written_in_version = 0;
  uint64_t content_hash = 0;
  std::vector<TilePartData> parts;  // in part order, complete, hash checked
};

// A tile the client holds (QueryRegion).
struct KnownTile {
  core::TileKey key;
  uint64_t content_hash = 0;
};

struct RegionQuery {
  std::string map_id;
  std::optional<BoundingBox> bbox;  // absent: the whole map
  std::vector<core::Layer> layers;  // empty: points
  int lod = 0;
  int64_t version = 0;  // 0: latest
  std::vector<KnownTile> known;
};

// The answer of QueryRegion: only what the client is missing, plus what it should drop.
struct RegionUpdate {
  std::string map_id;
  int64_t version = 0;
  std::vector<Tile> tiles;          // missing or changed, complete and hash-checked
  std::vector<core::TileKey> drop;  // known tiles no longer in the region at `version`
  uint32_t unchanged = 0;
};

struct DiffQuery {
  std::string map_id;
  int64_t from_version = 0;  // literal (0: the empty map)
  int64_t to_version = 0;    // 0: latest
  std::optional<BoundingBox> bbox;
  std::vector<core::Layer> layers;  // empty: every layer
  std::vector<int> lods;            // empty: every LOD
};

enum class ChangeKind { kAdded, kChanged, kRemoved };
const char* ChangeKindName(ChangeKind kind);  // "added", "changed", "removed"

struct TileChange {
  ChangeKind kind = ChangeKind::kAdded;
  core::TileKey key;
  uint64_t from_hash = 0;  // 0 when added
  uint64_t to_hash = 0;    // 0 when removed
  uint64_t to_bytes = 0;
  int64_t written_in_version = 0;
};

// A recognised object (objects layer) as a diff reports it.
struct ObjectRecord {
  std::string class_name;
  std::string model_id;
  core::Pose pose;  // map ← model
  double score = 0.0;
};

struct ObjectChange {
  ChangeKind kind = ChangeKind::kAdded;
  std::string object_id;
  std::optional<ObjectRecord> from;  // absent when added
  std::optional<ObjectRecord> to;    // absent when removed
};

struct MapDiff {
  std::string map_id;
  int64_t from_version = 0;
  int64_t to_version = 0;
  std::vector<TileChange> tiles;      // by key
  std::vector<ObjectChange> objects;  // by object_id
};

// Ends a running (or a later) Client::WatchMap from another thread: Cancel() makes the watch
// return OK as if its callback had returned false. Thread-safe; once cancelled, stays cancelled.
class WatchCanceller {
 public:
  void Cancel();
  bool cancelled() const;

 private:
  friend class Client;
  // False (and nothing attached) when already cancelled.
  bool Attach(grpc::ClientContext* context);
  void Detach();
  mutable std::mutex mu_;
  grpc::ClientContext* context_ = nullptr;  // guarded by mu_: the running watch's call
  bool cancelled_ = false;                  // guarded by mu_
};

struct WatchQuery {
  std::string map_id;
  std::optional<BoundingBox> bbox;
  std::vector<core::Layer> layers;  // empty: every layer
  int64_t from_version = 0;         // events for versions > from_version
  bool start_at_latest = false;     // only versions committed after the call starts
  // Ends the watch (OK) after this long; 0: until the callback returns false or an error.
  std::chrono::milliseconds duration{0};
  // Optional: lets another thread end the watch (WatchCanceller::Cancel).
  std::shared_ptr<WatchCanceller> canceller;
};

struct MapEvent {
  std::string map_id;
  int64_t version = 0;
  std::string cause;
  int64_t created_ns = 0;
  std::vector<core::TileKey> changed;
};

// Query.Localize (query.proto): one scan's pose in the map.
struct LocalizeQuery {
  std::string map_id;
  int64_t version = 0;  // 0: latest
  SensorKind sensor_kind = SensorKind::kLidar2dRotating;
  core::Pose extrinsic;             // base ← sensor
  core::EncodedCloud scan;          // core::EncodeDraco of the scan (sensor frame)
  std::optional<core::Pose> guess;  // map ← base; with both sigmas > 0
  double sigma_xy_m = 0.0;
  double sigma_yaw_rad = 0.0;
};

struct LocalizeResult {
  std::string map_id;
  int64_t version = 0;
  core::Pose pose;  // map ← base
  double score = 0.0;
  double runner_up_score = 0.0;
  core::Pose runner_up;
  bool unique = false;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // x [m], y [m], yaw [rad]
  double known_fraction = 0.0;
  uint32_t points_used = 0;
  uint64_t nodes_scored = 0;
  double angular_step_rad = 0.0;
  bool truncated = false;   // the search stopped at the server's work limit (not unique)
  bool grid_built = false;  // this call built the map's grid (not cached)
  double grid_ms = 0.0;
  double search_ms = 0.0;
};

struct GridQuery {
  std::string map_id;
  BoundingBox bbox;  // x, y extent
  double resolution_m = 0.05;
  double min_z = 0.0;  // obstacles: min_z <= z <= max_z (both 0: every z)
  double max_z = 0.0;
  double max_range_m = 0.0;  // 0: server default (10 m)
  int64_t version = 0;
};

// ROS nav_msgs/OccupancyGrid values: 0 free, 100 occupied, -1 unknown; row-major from the
// lower-left cell, x along a row.
struct OccupancyGrid {
  std::string map_id;
  int64_t version = 0;
  double resolution_m = 0.0;
  uint32_t width = 0;
  uint32_t height = 0;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  std::vector<int8_t> cells;
  int lod = 0;
  uint64_t occupied = 0;
  uint64_t free = 0;
  uint32_t poses = 0;
};

struct TrajectoryQuery {
  std::string map_id;
  std::string session_id;  // empty: every session
  std::string robot_id;    // empty: every robot
  int64_t version = 0;     // 0: latest
};

struct TrajectoryPose {
  std::string session_id;
  std::string robot_id;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;                       // the upload's time stamp
  ScanState state = ScanState::kUnspecified;  // kRegistered, kUnregistered or kReceived (pending)
  core::Pose odom_pose;  // map ← base from odometry, as uploaded (the same at every version)
  // map ← base registration started from: odom_pose re-anchored on the robot's earlier
  // corrections (odom_pose when pending); quality's correction is measured from it.
  core::Pose guess_pose;
  core::Pose pose;  // map ← base after registration (guess_pose when not registered)
  RegistrationQuality quality;
  int64_t version = 0;  // version that recorded the result (0 when pending)
  // As uploaded; a session with a planar laser has two poses per stamp (laser and 3D scan).
  SensorKind sensor_kind = SensorKind::kUnspecified;
};

struct Trajectory {
  std::string map_id;
  int64_t version = 0;
  std::vector<TrajectoryPose> poses;  // by session, then seq
};

struct SessionState {
  bool exists = false;    // false: nothing stored yet (last_seq 0)
  std::string robot_id;   // robot the session is bound to; empty when it does not exist
  uint64_t last_seq = 0;  // highest durable seq
  uint64_t scan_count = 0;
  std::string fingerprint{};       // ingest.proto SessionState.fingerprint; empty: none
  uint64_t first_missing_seq = 1;  // lowest seq >= 1 not stored (last_seq + 1 without gaps)
};

struct ClientOptions {
  std::chrono::milliseconds deadline = kDefaultDeadline;  // per unary call
};

class Client {
 public:
  explicit Client(std::shared_ptr<grpc::Channel> channel, ClientOptions options = {});
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  // ALREADY_EXISTS when the name is taken, INVALID_ARGUMENT for a bad name or settings.
  absl::StatusOr<MapSummary> CreateMap(const std::string& map_id, const std::string& description,
                                       const MapSettings& settings = {});
  // Folds old versions: keep `keep_from_version` and later, or (keep_from_version = 0) the last
  // `keep_last` versions.
  absl::StatusOr<CompactionResult> CompactMap(const std::string& map_id, int64_t keep_from_version,
                                              int64_t keep_last);
  // Asks for one full hybrid pass over the latest version (admin.proto RebuildHybrid); returns
  // that version. NOT_FOUND: unknown map; FAILED_PRECONDITION: the map has no version.
  absl::StatusOr<int64_t> RebuildHybrid(const std::string& map_id);
  // Every map, ordered by name.
  absl::StatusOr<std::vector<MapSummary>> ListMaps();
  // NOT_FOUND for an unknown map.
  absl::StatusOr<MapInfo> GetMapInfo(const std::string& map_id);
  // Adds a PLY model to the map's library (admin.proto UploadModel for the codes).
  absl::StatusOr<ModelInfo> UploadModel(const std::string& map_id, const std::string& model_id,
                                        const std::string& class_name, const std::string& mesh_ply,
                                        bool replace);
  // Built-in and uploaded models of the map, by id.
  absl::StatusOr<std::vector<ModelInfo>> ListModels(const std::string& map_id);
  // One model of the map's library with its mesh (query.proto GetModel for the codes).
  absl::StatusOr<ModelMesh> GetModel(const std::string& map_id, const std::string& model_id);
  // Last durable seq of a session (exists == false when nothing is stored yet).
  absl::StatusOr<SessionState> GetSessionState(const std::string& map_id,
                                               const std::string& session_id);

  // Tiles of one layer and LOD intersecting a box, at one version. NOT_FOUND: unknown map;
  // INVALID_ARGUMENT: bad layer / lod / box; OUT_OF_RANGE: version not (or no longer) readable.
  absl::StatusOr<TileList> ListTiles(const TileQuery& query);
  // One tile with all its parts (the streamed parts collected; the call's deadline covers the
  // whole stream). NOT_FOUND when the tile does not exist at `version` (0: latest). DATA_LOSS
  // when parts are missing, out of order or do not match the content hash.
  absl::StatusOr<Tile> GetTile(const std::string& map_id, const core::TileKey& key,
                               int64_t version);
  // Several tiles at one version, in `keys` order (one streamed call; the deadline covers it).
  // NOT_FOUND names the first key that does not exist at `version`; DATA_LOSS as GetTile.
  absl::StatusOr<std::vector<Tile>> GetTiles(const std::string& map_id,
                                             const std::vector<core::TileKey>& keys,
                                             int64_t version);
  // The tiles of a region the client is missing (or holds in another content), plus the known
  // keys to drop.
  absl::StatusOr<RegionUpdate> QueryRegion(const RegionQuery& query);
  // Tiles and recognised objects added, changed, removed between two versions.
  absl::StatusOr<MapDiff> GetDiff(const DiffQuery& query);
  // Calls `on_event` for every committed version touching the region, in order, until it returns
  // false (then OK), `duration` passes (OK) or the stream fails (the server's status; OUT_OF_RANGE
  // when the watcher fell behind compaction). Blocks the calling thread; query.canceller ends it
  // from another thread (OK).
  absl::Status WatchMap(const WatchQuery& query,
                        const std::function<bool(const MapEvent&)>& on_event);
  // A 2D occupancy grid of the points layer.
  absl::StatusOr<OccupancyGrid> GetOccupancyGrid(const GridQuery& query);
  // Poses of the map's scans at a version, by session then seq; scans without a result yet are
  // listed as kReceived with pose = odometry.
  absl::StatusOr<Trajectory> GetTrajectory(const TrajectoryQuery& query);
  // The scan's pose in the map (query.proto Localize for the codes).
  absl::StatusOr<LocalizeResult> Localize(const LocalizeQuery& query);

  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  const ClientOptions& options() const { return options_; }

 private:
  struct Stubs;
  // WatchMap's stream on `context` (deadline set, canceller attached).
  absl::Status WatchStream(const WatchQuery& query, grpc::ClientContext& context,
                           const std::function<bool(const MapEvent&)>& on_event);
  std::shared_ptr<grpc::Channel> channel_;
  const ClientOptions options_;
  std::unique_ptr<Stubs> stubs_;
};

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_CLIENT_H_
