// Simulated robots streaming live to a hybridmapd server through the client library
// (`hybridmap simulate --server ADDR --robots N`): robot k follows route k of the scene, in its
// own session, on its own thread, through client::ScanUploader (resume, retries, back-pressure).
#ifndef HYBRIDMAP_SIM_LIVE_STREAM_H_
#define HYBRIDMAP_SIM_LIVE_STREAM_H_

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/scan_uploader.h"
#include "sim/fleet.h"
#include "sim/scene.h"
#include "sim/simulation.h"

namespace hybridmap::sim {

// A Simulator as a client::ScanSource. Get(i) generates scan i (deterministic, so asking again
// after a reconnect returns the same scan). With `realtime`, Get(i) first waits until scan i's
// time stamp has come, measured from the first Get, as a live robot would. With a planar laser
// (SimulationOptions::planar_laser) the source interleaves it: index 2f is the laser's scan of
// frame f (sensor kind kLidar2dPlanar, the laser's extrinsic), 2f + 1 the main sensor's frame f
// (same stamp: the laser first, as `hybridmap upload` orders a run with a laser/ directory).
class SimulatorScanSource : public client::ScanSource {
 public:
  SimulatorScanSource(std::unique_ptr<Simulator> simulator, std::string name, bool realtime);
  // Realtime pacing on a clock shared with other sources (a fleet): scan i is due at
  // wall_ns + (stamp_ns(i) - clock_stamp_ns) instead of relative to this source's first Get.
  void ShareClock(int64_t clock_stamp_ns, int64_t wall_ns);
  size_t size() const override;
  absl::StatusOr<client::Scan> Get(size_t index) override;
  // When scan `index` was due (steady clock, ns): a live robot has it from then on. 0 before the
  // first Get (or ShareClock) and without realtime. Safe from any thread.
  int64_t DueWallNs(size_t index) const;

 private:
  std::unique_ptr<Simulator> simulator_;
  std::string name_;
  int per_frame_ = 1;  // 2 with a planar laser
  bool realtime_ = false;
  // The wall time of scan 0's stamp, 0 until known (the first Get or ShareClock).
  std::atomic<int64_t> start_wall_ns_{0};
};

struct LiveStreamOptions {
  std::string server;  // host:port
  std::string map_id;
  bool create_map = false;       // create the map first (an existing one is fine)
  int robots = 1;                // robot k (0-based) uses route k (docs/simulator.md)
  bool realtime = false;         // pace scans at their time stamps
  SimulationOptions simulation;  // robot and num_threads are set per robot
};

struct RobotStreamResult {
  std::string robot_id;
  std::string session_id;
  client::UploadResult upload;
  // With realtime: for each scan acknowledged REGISTERED, seconds from when it was due (the robot
  // had it) to its registration's acknowledgement (the map holds it), in ack order.
  std::vector<double> registration_lag_s;
};

// Runs every robot to completion (or failure) and reports each. The returned status is not OK
// only when the run could not start (bad options, scene, map creation).
absl::StatusOr<std::vector<RobotStreamResult>> StreamRobots(const Scene& scene,
                                                            const LiveStreamOptions& options);

// A fleet (sim/fleet.h) streamed live: each robot in its own session (robot id = its fleet id,
// run "<scene>_fleet_seed<N>"), on its own thread, each seeing the others; with
// options.realtime every scan is sent at its stamp on the fleet's one clock.
// options.simulation and options.robots are not used (the fleet has its robots' options).
absl::StatusOr<std::vector<RobotStreamResult>> StreamFleet(const Scene& scene,
                                                           const FleetSpec& fleet,
                                                           const LiveStreamOptions& options);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_LIVE_STREAM_H_
