// Where the ingest handler hands a stored scan for registration, and what comes back: the seam
// between the gRPC handlers and the engine's map workers. hybridmapd uses MapWorkerPool
// (engine/map_worker.h); handler tests use a fake that answers at once.
#ifndef HYBRIDMAP_ENGINE_REGISTRATION_QUEUE_H_
#define HYBRIDMAP_ENGINE_REGISTRATION_QUEUE_H_

#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "core/point_cloud.h"
#include "core/pose.h"
#include "core/tile_key.h"

namespace hybridmap::engine {

// What happened to one scan.
struct RegistrationOutcome {
  int64_t scan_id = 0;
  std::string session;
  uint64_t seq = 0;
  bool registered = false;
  // Held: its session's odometry frame is its own and the session is not localised in the map
  // yet; nothing was written for it (it stays pending) and `reason` says how far the search got.
  bool held = false;
  std::string reason;  // when not registered
  core::Pose pose;     // corrected map ← base (the guess when not registered)
  double fitness_rmse_m = 0.0;
  double inlier_ratio = 0.0;
  int iterations = 0;
  bool converged = false;
  double correction_m = 0.0;
  double correction_rad = 0.0;
  core::Version version = 0;  // the commit containing the result; 0 when the commit failed
  absl::Status status;        // not OK when the result could not be committed
};

struct RegistrationJob {
  int64_t scan_id = 0;
  std::string map_name;
  std::string session;
  // The robot's odometry is one frame across its sessions (a new session after a server restart
  // continues it): the registrar anchors each robot's guesses on that robot's own scans.
  std::string robot;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;         // when the scan was taken (ScanHeader.stamp_ns)
  int sensor_kind = 0;          // hybridmap.v1.SensorKind
  core::PointCloud cloud;       // sensor frame
  core::Pose odom_pose;         // map ← base (own_odom_frame: odom ← base)
  core::Pose extrinsic;         // base ← sensor
  bool own_odom_frame = false;  // ingest.proto ScanHeader.own_odom_frame (the session's)
  std::function<void(const RegistrationOutcome&)> on_done;  // optional
  // A retry of a scan refused earlier (the worker's own, once the map around it grew): when it
  // is refused again nothing is written for it.
  bool retry = false;
  // A held scan registered once its session was localised (a retry whose result is written
  // whatever it is: nothing was written for it before).
  bool released = false;
};

class RegistrationQueue {
 public:
  virtual ~RegistrationQueue() = default;
  // Queues a stored scan for registration; may block while the map's queue is full (flow
  // control). `job.on_done`, when set, is called once with the outcome, on another thread.
  // UNAVAILABLE once stopping; INTERNAL when the map's worker could not start.
  virtual absl::Status Enqueue(RegistrationJob job) = 0;
  // Admin.DeleteMap: ends the map's registration and drops all it keeps in memory. Waits for the
  // batch in progress; the scans still queued are not registered (their on_done gets `why`),
  // and Enqueue for the map answers `why` until ReopenMap. A queue that keeps nothing per map
  // (a test's) does nothing.
  virtual void CloseMap(const std::string& /*map*/, const absl::Status& /*why*/) {}
  virtual void ReopenMap(const std::string& /*map*/) {}
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_REGISTRATION_QUEUE_H_
