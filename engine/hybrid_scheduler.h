// The background hybrid pass (issue 5): after registration commits, the hybrid layers
// (structure, objects, meshes, clusters) of a map are recomputed where points changed and
// committed as ONE new version per pass (cause "hybrid pass").
//
//   poll latest versions ─► map behind its hybrid state? ─► wait settle_ms without a new commit
//   (at most max_delay_ms) ─► dirty boxes = LOD-0 point tiles changed in versions (S_prev, S]
//   ─► previous = hybrid layers at S ─► builder (UpdateHybridMap over the dirty boxes, reading
//   the LOD-0 point tiles at S its region needs; BuildHybridMap over every point for the first
//   pass) ─► tiles (core/hybrid_codec.h) ─► commit
//   only the tiles whose content changed, with hybrid_source_version = S.
//
// Concurrency contract: one scheduler thread for every map, with its own writer and reader
// MapStore connections, running at a lower CPU priority (nice +10) than registration; the write
// lock is held only for the commit itself, so registration keeps its rate. Bursts of commits are
// coalesced by the settle delay. Nothing is kept only in memory: where a map's pass stands is in
// the database (hybrid_state), so a restart resumes where it stopped. Start/Stop from one thread;
// the rest is internal.
#ifndef HYBRIDMAP_ENGINE_HYBRID_SCHEDULER_H_
#define HYBRIDMAP_ENGINE_HYBRID_SCHEDULER_H_

#include <Eigen/Geometry>
#include <atomic>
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

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/hybrid_map.h"
#include "core/point_cloud.h"
#include "core/tile_key.h"
#include "engine/commit_listener.h"
#include "mapping/hybrid/pass.h"
#include "storage/map_store.h"

namespace hybridmap::engine {

inline constexpr char kHybridPassCause[] = "hybrid pass";

// Reads the map's LOD-0 points at the source version from the point tiles `wanted` accepts
// (x-y square of the tile: lo, hi; a null function = every tile).
using TileFilter = std::function<bool(const Eigen::Vector2f& lo, const Eigen::Vector2f& hi)>;
using PointLoader = std::function<absl::StatusOr<core::PointCloud>(const TileFilter& wanted)>;

// What a builder gets for one pass.
struct HybridPassInput {
  PointLoader load_points;                    // LOD-0 points at the source version
  const core::HybridMap* previous = nullptr;  // hybrid layers at the source version (may be empty)
  // One box per LOD-0 point tile changed since the last pass; absent: recompute everything.
  std::optional<std::vector<Eigen::AlignedBox3f>> dirty;
  const mapping::RecognitionLibrary* library = nullptr;
};
using HybridBuilder = std::function<absl::StatusOr<core::HybridMap>(const HybridPassInput&)>;

// The first paper's pass (mapping/hybrid/pass.h): UpdateHybridMap over the dirty boxes,
// reading only the point tiles its region needs (PlanHybridUpdate); BuildHybridMap over every
// point (ids kept from `previous`) when there is no dirty region or no previous map.
HybridBuilder PaperHybridBuilder(const mapping::HybridOptions& options);

struct HybridSchedulerOptions {
  // Where the maps live: the scheduler opens a writer and a reader connection through it.
  std::shared_ptr<const storage::MapStoreBackend> store;
  std::string models_dir;     // built-in library (RecognitionLibrary::Load); empty: none
  int settle_ms = 1000;       // quiet time after the last commit before a pass
  int max_delay_ms = 15'000;  // a pass starts at the latest this long after the first change
  int poll_ms = 200;          // how often latest versions are looked at
  int retry_ms = 5000;        // after a failed pass
  int nice_increment = 10;    // the scheduler thread's CPU priority below registration
  bool background = true;     // false: no thread; passes only through RunPassNow (tools, tests)
  CommitListener on_commit;   // called after each version a pass commits (scheduler thread)
};

// One pass's outcome, for logs and tests.
struct HybridPassReport {
  std::string map_name;
  core::Version source_version = 0;
  core::Version committed_version = 0;  // 0: nothing changed, coverage recorded only
  size_t input_points = 0;
  size_t tiles_put = 0;
  size_t tiles_removed = 0;
  bool full = false;     // whole map, not a dirty box
  bool rebuild = false;  // answered a requested rebuild (MapStore::RequestHybridRebuild)
  double seconds = 0.0;
};

class HybridScheduler {
 public:
  HybridScheduler(HybridSchedulerOptions options, HybridBuilder builder);
  ~HybridScheduler();  // Stop()s
  HybridScheduler(const HybridScheduler&) = delete;
  HybridScheduler& operator=(const HybridScheduler&) = delete;

  // Opens the connections and starts the thread, which first loads the built-in library (an
  // unreadable library disables the pass, logged). Maps already behind their hybrid state (e.g.
  // after a restart) get a pass soon after.
  absl::Status Start();
  // Finishes the pass in progress (if any), then joins.
  void Stop();

  // Runs one pass of `map_name` now, on the calling thread (only with background = false).
  absl::StatusOr<HybridPassReport> RunPassNow(const std::string& map_name);

  // Passes committed or recorded since Start (for tests and logs).
  uint64_t passes_done() const { return passes_done_.load(); }

 private:
  struct MapClock {
    core::Version seen = -1;  // latest version seen at the last poll
    std::optional<std::chrono::steady_clock::time_point> first_change, last_change;
    std::optional<std::chrono::steady_clock::time_point> retry_after;
  };
  void Loop();
  // Maps whose latest version is past their hybrid state, with their clocks updated.
  absl::Status Poll();
  absl::StatusOr<HybridPassReport> Pass(const std::string& map_name);
  absl::StatusOr<const mapping::RecognitionLibrary*> LibraryFor(const std::string& map_name);
  absl::Status LoadBuiltinLibrary();

  const HybridSchedulerOptions options_;
  const HybridBuilder builder_;
  std::unique_ptr<storage::MapStore> writer_;
  std::unique_ptr<storage::MapStore> reader_;
  mapping::RecognitionLibrary builtin_;  // scheduler thread only (after Start)
  bool builtin_loaded_ = false;
  // Per map: the library (built-in + uploaded) and the uploads it was built from.
  struct MapLibrary {
    std::string key;  // model ids and upload times
    mapping::RecognitionLibrary library;
  };
  std::map<std::string, MapLibrary> libraries_;  // scheduler thread only
  std::map<std::string, MapClock> clocks_;       // scheduler thread only

  std::mutex mu_;
  std::condition_variable wake_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::thread thread_;
  std::atomic<uint64_t> passes_done_{0};
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_HYBRID_SCHEDULER_H_
