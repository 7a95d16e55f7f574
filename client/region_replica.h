// A local replica of one region of a map, kept current from the server: one initial QueryRegion,
// then WatchMap; every event that touches the replica's layers and LOD asks QueryRegion again
// (latest version) with the tiles held (key + content hash), so only changed tiles come back and
// the server's drop list removes tiles gone from the region. This is how a robot sees what the
// others mapped (docs/query.md, "Replica").
//
// Consistency: a snapshot always holds the tiles of exactly one version (the one QueryRegion
// answered at), never a mix. Events arriving while a query runs are folded into the next one;
// events at or below the replica's version are skipped.
//
// Failures: a broken watch stream or a failed query (UNAVAILABLE, DEADLINE_EXCEEDED, ...) is
// retried with the client's backoff (client/backoff.h) from the replica's version; OUT_OF_RANGE
// (fell behind compaction) resyncs with the known tiles. Codes that retrying cannot fix
// (NOT_FOUND, INVALID_ARGUMENT, PERMISSION_DENIED, UNAUTHENTICATED, FAILED_PRECONDITION, DATA_LOSS
// from the directory) end the replica: running() turns false and final_status() says why.
//
// Directory (optional): the replica is persisted as one file per tile part (the server's encoded
// payload, e.g. a Draco point cloud for the points layer:
// `<layer>_<lod>_<ix>_<iy>_<iz>.<part>.drc`) and `manifest.txt` (map, LOD, layers, box, version,
// every tile's hash and parts), written atomically after the tiles of each update. Start() resumes
// from it: the tiles whose files are intact are sent as known, so a restart only fetches what
// changed meanwhile.
//
// Thread safety: every public method may be called from any thread. Callbacks run on the
// replica's own thread, one at a time; they must not call Stop().
#ifndef HYBRIDMAP_CLIENT_REGION_REPLICA_H_
#define HYBRIDMAP_CLIENT_REGION_REPLICA_H_

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/backoff.h"
#include "client/client.h"
#include "core/draco_codec.h"
#include "core/tile_key.h"

namespace hybridmap::client {

inline constexpr char kReplicaManifestName[] = "manifest.txt";
inline constexpr int kReplicaManifestFormat = 1;
// Before a retry after UNAVAILABLE: how long to wait for the channel to (re)connect by default,
// and how often Stop() is checked meanwhile.
inline constexpr std::chrono::milliseconds kReplicaConnectWait{1'000};
inline constexpr std::chrono::milliseconds kReplicaStopPoll{100};

struct RegionReplicaOptions {
  std::string map_id;
  std::optional<BoundingBox> bbox;  // absent: the whole map
  std::vector<core::Layer> layers;  // empty: points
  int lod = 0;                      // 0..core::kLodCount-1
  std::string directory;            // empty: memory only
  BackoffOptions backoff;           // between reconnection attempts
  // After an UNAVAILABLE and its backoff: how long to wait for the channel to reconnect (gRPC's
  // own reconnection backoff reset first). 0: do not wait — required for channels without a
  // connectivity state (grpc::Server::InProcessChannel).
  std::chrono::milliseconds connect_wait = kReplicaConnectWait;
};

// One tile as the replica holds it (the server's parts, hash checked by the client).
struct ReplicaTile {
  core::TileKey key;
  int64_t written_in_version = 0;
  uint64_t content_hash = 0;
  std::vector<TilePartData> parts;
};

using ReplicaTiles = std::map<core::TileKey, std::shared_ptr<const ReplicaTile>>;

// An immutable view of the replica: the tiles of `version`.
struct ReplicaSnapshot {
  int64_t version = 0;  // 0: not synchronised yet (and nothing resumed from the directory)
  std::shared_ptr<const ReplicaTiles> tiles;
};

// What one update changed.
struct ReplicaUpdate {
  int64_t from_version = 0;
  int64_t version = 0;  // the replica's version afterwards
  std::vector<core::TileKey> added;
  std::vector<core::TileKey> changed;
  std::vector<core::TileKey> removed;
  uint32_t unchanged = 0;
  bool initial = false;  // the first synchronisation after Start()
  // The event that asked for this update (0 / epoch for the initial one): its version's commit
  // time on the server's clock, ns since the Unix epoch, and when the event arrived here.
  int64_t event_version = 0;
  int64_t commit_ns = 0;
  std::chrono::system_clock::time_point event_received{};
  std::chrono::system_clock::time_point applied{};  // when the snapshot was published
};

class RegionReplica {
 public:
  using UpdateCallback = std::function<void(const ReplicaUpdate&)>;
  // A failure that will be retried after `retry_in` (the replica keeps its tiles meanwhile).
  using ErrorCallback =
      std::function<void(const absl::Status& status, std::chrono::milliseconds retry_in)>;

  // `client` must outlive the replica.
  RegionReplica(Client& client, RegionReplicaOptions options);
  ~RegionReplica();  // Stop()
  RegionReplica(const RegionReplica&) = delete;
  RegionReplica& operator=(const RegionReplica&) = delete;

  // Set before Start().
  void set_on_update(UpdateCallback callback) { on_update_ = std::move(callback); }
  void set_on_error(ErrorCallback callback) { on_error_ = std::move(callback); }

  // Checks the options, loads the directory (when set; created if missing) and starts the
  // replica's thread. INVALID_ARGUMENT: bad options; FAILED_PRECONDITION: the directory holds a
  // replica of another map / LOD / layers / box; DATA_LOSS: an unreadable manifest. Does not wait
  // for the server (see WaitForVersion).
  absl::Status Start();
  // Ends the watch and any wait, joins the thread. Idempotent.
  void Stop();

  ReplicaSnapshot snapshot() const;
  int64_t version() const;
  // Until the replica has synchronised with the server since Start() at a version >= `version`
  // (true), `timeout` passes or it stopped (false).
  bool WaitForVersion(int64_t version, std::chrono::milliseconds timeout) const;
  // False once stopped or ended by a permanent error.
  bool running() const;
  // OK while running or after Stop(); the error that ended the replica otherwise.
  absl::Status final_status() const;
  // The latest failure (OK after a successful synchronisation).
  absl::Status last_error() const;

 private:
  void Run();
  // One QueryRegion at the latest version with the known tiles; publishes and persists.
  absl::Status Synchronise(int64_t event_version, int64_t commit_ns,
                           std::chrono::system_clock::time_point received, bool initial);
  // Watches from the replica's version; synchronises on every relevant event.
  absl::Status Follow();
  bool Relevant(const MapEvent& event) const;
  void Publish(ReplicaSnapshot next, const ReplicaUpdate& update);
  // Waits `delay` unless Stop() comes first (false then).
  bool Sleep(std::chrono::milliseconds delay);
  // Restarts gRPC's connection attempt and waits for it (at most options_.connect_wait); false
  // when Stop() came first.
  bool AwaitConnection();
  bool stopping() const;

  Client& client_;
  const RegionReplicaOptions options_;
  UpdateCallback on_update_;
  ErrorCallback on_error_;
  std::thread thread_;
  std::shared_ptr<WatchCanceller> canceller_;
  bool persist_failed_ = false;  // the replica's thread only: writing the directory failed
  bool progress_ = false;        // the replica's thread only: synchronised since the last failure

  mutable std::mutex mu_;
  mutable std::condition_variable cv_;
  ReplicaSnapshot snapshot_;   // guarded by mu_
  bool synchronised_ = false;  // guarded by mu_: snapshot_ came from the server since Start()
  bool stop_ = false;          // guarded by mu_
  bool running_ = false;       // guarded by mu_
  absl::Status final_status_;  // guarded by mu_
  absl::Status last_error_;    // guarded by mu_
};

// The points of a points-layer tile, every part decoded (core::DecodeDraco), map frame.
absl::StatusOr<core::PointCloud> DecodeTilePoints(const ReplicaTile& tile,
                                                  const core::DracoDecodeLimits& limits = {});

// --- The directory format (region_replica_store.cc) --------------------------------------------

struct ReplicaManifest {
  int format = kReplicaManifestFormat;
  std::string map_id;
  int lod = 0;
  std::vector<core::Layer> layers;
  std::optional<BoundingBox> bbox;
  int64_t version = 0;
  std::vector<ReplicaTile> tiles;  // parts without data (codec, codec_version, point_count only)
};

// The manifest of `directory`; NOT_FOUND when there is none, DATA_LOSS when it does not parse.
absl::StatusOr<ReplicaManifest> ReadReplicaManifest(const std::string& directory);
// The tiles of the manifest whose part files are present and match the content hash (others are
// left out: they will be fetched again).
ReplicaTiles LoadReplicaTiles(const std::string& directory, const ReplicaManifest& manifest);
// Writes the changed tiles' part files, then the manifest (atomically: temporary file + rename),
// then deletes the part files of `removed`. INTERNAL naming the file on an I/O error.
absl::Status WriteReplica(const std::string& directory, const ReplicaManifest& manifest,
                          const std::vector<const ReplicaTile*>& written,
                          const std::vector<core::TileKey>& removed);
// "points_0_3_-1_0.0.drc": the file of part `part` of `key` (codec "draco": .drc, else .bin).
std::string ReplicaPartFileName(const core::TileKey& key, size_t part, const std::string& codec);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_REGION_REPLICA_H_
