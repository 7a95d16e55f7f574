// Recorded runs (the simulator's output directories) and registering one end to end, for the
// accuracy tests and the pipeline benchmark.
#ifndef HYBRIDMAP_MAPPING_TESTING_SIM_RUN_H_
#define HYBRIDMAP_MAPPING_TESTING_SIM_RUN_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/point_cloud.h"
#include "core/pose.h"
#include "mapping/geometry/ate.h"
#include "mapping/registration/scan_registrar.h"

namespace hybridmap::mapping::testing {

struct SimRun {
  std::vector<core::PointCloud> scans;  // sensor frame
  std::vector<core::Pose> odometry;     // map ← base (poses.txt)
  std::vector<int64_t> stamps_ns;       // of the scans (poses.txt)
  std::vector<core::Pose> truth;        // map ← base (groundtruth.txt); empty when absent
  core::Pose extrinsic;                 // base ← sensor
  // The planar laser's scans (the run's laser/ directory), one per scan at the same odometry;
  // empty when the run has none.
  std::vector<core::PointCloud> laser_scans;
  core::Pose laser_extrinsic;  // base ← laser
};
// Reads scan_*.pcd, poses.txt, extrinsic.txt and groundtruth.txt (optional) of `directory`, and
// its laser/ run when there is one.
absl::StatusOr<SimRun> LoadRun(const std::string& directory);

// The simulator binary: $HYBRIDMAP_SIM_BINARY, else `default_path`; empty when not executable.
std::string FindSimulator(const std::string& default_path);
// Runs `simulator simulate --scene scene --sensor sensor --out out_dir [extra]`.
absl::Status Simulate(const std::string& simulator, const std::string& scene,
                      const std::string& sensor, const std::string& out_dir,
                      const std::string& extra_args = "");

// Simulates `scene` with `sensor` and `extra_args` into a temporary directory once per process
// (cached by those arguments, never freed) and loads the run. NOT_FOUND when the simulator
// (FindSimulator(default_simulator)) or the scene is missing — the caller skips; other errors
// when the simulation or the loading fails.
absl::StatusOr<const SimRun*> CachedSimRun(const std::string& default_simulator,
                                           const std::string& scene, const std::string& sensor,
                                           const std::string& extra_args = "");

struct RunReport {
  std::vector<ScanResult> results;  // map_points dropped to save memory
  std::vector<core::Pose> estimate;
  TrajectoryError registered;
  TrajectoryError odometry;
  int unregistered = 0;
  int laser_unregistered = 0;  // of the planar laser's scans
  StageTimesMs median_ms;      // per stage, over the scans after the first
  StageTimesMs mean_ms;        // the same scans: periodic work (submap rebuilds) shows here
  double scans_per_s = 0.0;
};
// Registers every scan of `run` with a fresh ScanRegistrar: with a planar laser, its scan i
// (AddPlanarLaserScan) just before scan i. Times per stage include the laser's; the errors are
// the main sensor's scans'.
absl::StatusOr<RunReport> RegisterRun(const SimRun& run, const ScanRegistrarOptions& options);

}  // namespace hybridmap::mapping::testing

#endif  // HYBRIDMAP_MAPPING_TESTING_SIM_RUN_H_
