// The per-map registration workers: one thread and one writer connection per map, the only code
// that changes a map's tiles and versions (STYLE: RPC threads enqueue; one owner changes a map).
//
// Ingest handlers Enqueue() each stored scan with its decoded cloud. Enqueue blocks while the
// map's queue is full, so a fast robot is slowed down by flow control (its stream stops being
// read), never dropped. The worker takes up to `max_batch_scans` queued scans at a time,
// registers each (mapping::ScanRegistrar), merges the accepted points into the tiles of every
// LOD, and commits ONE version that contains the whole batch (per-scan registration results
// included), then calls `on_commit` (e.g. to wake map watchers) and each job's `on_done` with the
// outcome and that version. A planar laser's scan (sensor kind 5, SENSOR_KIND_LIDAR_2D_PLANAR)
// goes to ScanRegistrar::AddPlanarLaserScan: its result is stored and acked like any scan's, it
// adds no tile points; a batch of only such scans still commits a version (it records their
// results, as a batch of unregistered scans does). The registrar's options follow the map's main
// sensor, the first stored scan that is not a planar laser's (see EnsureRegistrar).
//
// Start-up recovery: scans stored but not yet registered (a crash, a shutdown with a backlog) are
// re-queued from the database, the registrar's local map is seeded from the current LOD 0 tiles
// and its 2D laser map rebuilt from the registered planar-laser scans at their corrected poses,
// so a restart continues the map instead of starting a new one. Recovery commits early and often:
// its first version holds one scan, each next one twice as many, up to `max_batch_scans`.
//
// A failed commit (or store read) loses nothing acknowledged and needs no restart: the worker
// drops what it holds in memory (registrar, tiles, held and refused scans), waits (100 ms,
// doubling to 5 s while the store keeps failing), reloads the map from the store and registers
// every scan the store holds without a result again, as a start-up recovery would. The failed
// batch's on_done get the store's error at once; their scans are committed by the retry.
//
// Thread safety: Enqueue/Stop may be called from any thread. on_done runs on the worker thread.
#ifndef HYBRIDMAP_ENGINE_MAP_WORKER_H_
#define HYBRIDMAP_ENGINE_MAP_WORKER_H_

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "core/point_cloud.h"
#include "core/pose.h"
#include "core/tile_key.h"
#include "engine/commit_listener.h"
#include "engine/registration_queue.h"
#include "storage/map_store.h"

namespace hybridmap::engine {

inline constexpr size_t kDefaultQueueScans = 64;
inline constexpr size_t kDefaultMaxBatchScans = 16;
// Tile parts: Draco quantisation of positions over a tile's extent (8 m / 2^16 ≈ 0.12 mm).
inline constexpr int kTileQuantizationBits = 16;

struct MapWorkerOptions {
  // Where the maps live: each worker opens its own writer connection through it. Required.
  std::shared_ptr<const storage::MapStoreBackend> store;
  size_t queue_scans = kDefaultQueueScans;         // per map; Enqueue blocks beyond it
  size_t max_batch_scans = kDefaultMaxBatchScans;  // scans per committed version, at most
  // Moving things leave no trail: points of voxels later scans saw through leave the LOD 0 tiles
  // (and are rebuilt out of the coarser LODs) in the version of the batch that saw through them
  // (mapping/geometry/free_space.h, docs/mapping.md "Moving things"). Off: naive accumulation.
  bool clear_free_space = true;
  // Called after every committed version (before the jobs' on_done), on the worker thread.
  CommitListener on_commit;
};

class MapWorker;

// The engine's RegistrationQueue: one MapWorker (thread, writer connection, registrar) per map,
// started on its first job.
class MapWorkerPool final : public RegistrationQueue {
 public:
  explicit MapWorkerPool(MapWorkerOptions options);
  ~MapWorkerPool() override;  // Stop()s
  MapWorkerPool(const MapWorkerPool&) = delete;
  MapWorkerPool& operator=(const MapWorkerPool&) = delete;

  // Starts a worker for every map with pending scans and re-queues them. Call once, before
  // serving. Errors are per map and logged; the pool keeps going.
  absl::Status Recover(storage::MapStore& reader);

  // Queues a stored scan for registration; blocks while the map's queue is full.
  // UNAVAILABLE once stopping; INTERNAL when the map's worker could not start.
  absl::Status Enqueue(RegistrationJob job) override;
  void CloseMap(const std::string& map, const absl::Status& why) override;
  void ReopenMap(const std::string& map) override;

  // Finishes the batch in progress of every map, then joins. Scans still queued stay pending in
  // the database and are recovered at the next start.
  void Stop();

 private:
  absl::StatusOr<std::shared_ptr<MapWorker>> WorkerFor(const std::string& map_name);

  const MapWorkerOptions options_;
  std::mutex mu_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  // Shared with the Enqueue calls under way: a worker CloseMap removes goes once they are done.
  std::map<std::string, std::shared_ptr<MapWorker>> workers_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, absl::Status> closed_ ABSL_GUARDED_BY(mu_);  // CloseMap's `why`
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_MAP_WORKER_H_
