// One simulated robot run in a scene: trajectory (truth and drifting odometry), and scans
// generated on demand with Embree ray casting and a sensor model.
//
// Determinism: everything depends only on (scene, options). Scan(i) seeds its own
// std::mt19937_64 from (seed, robot, i) and ray casting is order-independent, so scan i has the
// same bytes whatever the thread count or the order scans are asked for.
// Thread safety: one thread at a time per Simulator (Scan() moves the people).
#ifndef HYBRIDMAP_SIM_SIMULATION_H_
#define HYBRIDMAP_SIM_SIMULATION_H_

#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/point_cloud.h"
#include "core/pose.h"
#include "sim/motion.h"
#include "sim/raycaster.h"
#include "sim/scene.h"
#include "sim/sensors.h"

namespace hybridmap::sim {

enum class SensorType { kLms200, kSr4000 };
enum class RunMode { kStopAndScan, kContinuous };
// Where the odometry starts: at the true start in the map frame (the ground-truth frame), or at
// the robot's own origin (identity: x = y = yaw = 0), as a robot that boots without knowing
// where it is in the map.
enum class OdometryOrigin { kMap, kOwn };

absl::StatusOr<SensorType> ParseSensorType(const std::string& name);  // "lms200" | "sr4000"
std::string SensorTypeName(SensorType type);
absl::StatusOr<OdometryOrigin> ParseOdometryOrigin(const std::string& name);  // "map" | "own"
std::string OdometryOriginName(OdometryOrigin origin);

struct SimulationOptions {
  SensorType sensor = SensorType::kLms200;
  RunMode mode = RunMode::kStopAndScan;
  uint64_t seed = 1;
  int robot = 0;                // 0: scene.robot.path; k > 0: scene.robot.extra_paths[(k-1) % n]
  int stops = 10;               // stop-and-scan: scans evenly spaced along the route, ends included
  int frames = 300;             // continuous: frames at rate_hz
  double rate_hz = 10.0;        // continuous: 10..30 Hz
  double speed_m_s = 0.0;       // continuous: 0 = cover the route in `frames` (at most kMaxSpeed)
  double stop_speed_m_s = 0.5;  // stop-and-scan: driving speed between stops (time stamps)
  double scan_duration_s = 10.0;  // stop-and-scan: time standing at each stop
  int64_t start_stamp_ns = 1'000'000'000;
  // The stamp at which the scene's people start walking: a fleet's shared clock (0: the run's
  // start_stamp_ns).
  int64_t clock_start_ns = 0;
  // Where the run starts and how much of the route it covers: from start_at_m along the route
  // (along the reversed route, from its end, with `reverse`: the robot drives it backwards), to
  // the route's end or length_m further (0: to the end). Stops are spread evenly over that part,
  // ends included; a continuous run covers it.
  double start_at_m = 0.0;
  bool reverse = false;
  double length_m = 0.0;
  bool people = false;  // move the scene's people
  // Continuous: keep only keyframes, as a robot that sends a scan per metre or per 30° does: a
  // frame whose odometry moved keyframe_spacing_m or turned keyframe_spacing_rad since the last
  // kept one (the first frame is kept). 0 and 0: every frame.
  double keyframe_spacing_m = 0.0;
  double keyframe_spacing_rad = 0.0;
  int num_threads = 0;  // ray casting threads (0: all cores)
  OdometryOptions odometry;
  // kOwn: odometry(i) = truth(0)⁻¹ ∘ (the kMap run's odometry(i)), the same drift; the truth
  // stays in the map frame. Not with a start offset (odometry.start_offset_*), which is a map
  // origin's.
  OdometryOrigin odom_origin = OdometryOrigin::kMap;
  Lms200Options lms200;
  Sr4000Options sr4000;
  // Continuous runs: a fixed horizontal 2D laser beside the main sensor, as on the SR4000
  // paper's robot (its poses came from 2D laser SLAM): one 180° fan per frame, at the frame's
  // time stamp and pose, mounted `PlanarLaserExtrinsic()`.
  bool planar_laser = false;
  Lms200Options planar_laser_options = PlanarLaserDefaults();
  static Lms200Options PlanarLaserDefaults();
};

// Where the planar laser sits (base ← laser): 0.2 m ahead of the base, 0.3 m up, its fan
// (the sensor's x–z plane) turned into the horizontal.
core::Pose PlanarLaserExtrinsic();

inline constexpr double kMaxContinuousSpeedMS = 1.2;
inline constexpr double kOdometryStepM = 0.05;  // odometry is integrated at this spacing

// Another robot of a fleet as this one's sensors see it: a solid box (base at the centre of its
// bottom face, x forward) at the robot's true pose at each scan's stamp.
struct MovingRobot {
  std::string id;  // its surface id, "robot:<fleet id>"
  Eigen::Vector3d size_m = Eigen::Vector3d(0.5, 0.5, 1.0);
  std::shared_ptr<const RouteMotion> motion;
  // Seen only at stamps in [from_ns, to_ns] (a robot not yet started or gone); elsewhere its box
  // is out of every sensor's range.
  int64_t from_ns = std::numeric_limits<int64_t>::min();
  int64_t to_ns = std::numeric_limits<int64_t>::max();
};
// The robot's box at `pose` (map frame), or far out of range outside its [from_ns, to_ns].
TriangleMesh RobotMesh(const MovingRobot& robot, const Pose2D& pose, int64_t stamp_ns);

// Where a run with `options` truly drives, at any stamp (what Simulator::motion() gives, without
// building the scene's geometry): for the other robots of a fleet.
absl::StatusOr<RouteMotion> PlanRouteMotion(const Scene& scene, const SimulationOptions& options);

struct SimulatedScan {
  int index = 0;
  int64_t stamp_ns = 0;
  core::Pose odometry;     // odom ← base from drifting odometry (odom = map with kMap origin)
  core::Pose truth;        // map ← base, true
  core::PointCloud cloud;  // sensor frame
  // Per point: the surface it came from (index into Simulator::surface_ids()), or
  // kLabelNoise / kLabelMixedPixel.
  std::vector<int32_t> labels;
};

class Simulator {
 public:
  // `robots`: the other robots of a fleet, seen as moving boxes (surfaces after the people).
  static absl::StatusOr<std::unique_ptr<Simulator>> Create(const Scene& scene,
                                                           const SimulationOptions& options,
                                                           std::vector<MovingRobot> robots = {});
  int num_scans() const { return static_cast<int>(stamps_ns_.size()); }
  const core::Pose& extrinsic() const { return extrinsic_; }  // base ← sensor
  const std::vector<ObjectTruth>& objects() const { return geometry_.objects; }
  // What a label means: "structure", an object's id, a person's id, then the other robots'
  // ("robot:<id>"); by surface index.
  std::vector<std::string> surface_ids() const;
  const SensorModel& sensor() const { return *sensor_; }
  int64_t stamp_ns(int i) const { return stamps_ns_[static_cast<size_t>(i)]; }
  const core::Pose& truth(int i) const { return truth_[static_cast<size_t>(i)]; }
  const core::Pose& odometry(int i) const { return odometry_[static_cast<size_t>(i)]; }
  // Seconds since the clock's start (SimulationOptions::clock_start_ns, by default the run's):
  // where the people are, PersonPosition(people()[k], time_s(i)).
  double time_s(int i) const {
    return static_cast<double>(stamps_ns_[static_cast<size_t>(i)] - clock_start_ns()) * 1e-9;
  }
  int64_t clock_start_ns() const {
    return options_.clock_start_ns != 0 ? options_.clock_start_ns : options_.start_stamp_ns;
  }
  // Where the robot truly is at any stamp (standing at its start before the run, at its last
  // pose after it): truth(i) == motion().At(stamp_ns(i)).To3D().
  const RouteMotion& motion() const { return *motion_; }
  // The people that move in this run (none without SimulationOptions::people).
  const std::vector<Person>& people() const { return people_; }
  // The other robots of a fleet this one sees.
  const std::vector<MovingRobot>& robots() const { return robots_; }

  // Scan i (0 <= i < num_scans()).
  absl::StatusOr<SimulatedScan> Scan(int i);
  // The true ray hits of scan i (what Scan measures), for tests and benchmarks.
  absl::Status CastScan(int i, std::vector<RayHit>* hits);

  // With SimulationOptions::planar_laser: the planar laser's scan at frame i (same time stamp,
  // odometry and truth as Scan(i); points in the laser frame, extrinsic laser_extrinsic()).
  bool has_planar_laser() const { return laser_ != nullptr; }
  const core::Pose& laser_extrinsic() const { return laser_extrinsic_; }
  absl::StatusOr<SimulatedScan> LaserScan(int i);

 private:
  Simulator() = default;
  absl::Status PlanTrajectory(const Scene& scene);
  // Drops the planned frames that are not keyframes (SimulationOptions::keyframe_spacing_m).
  void KeepKeyframes();
  absl::Status Cast(int i, const SensorModel& sensor, const core::Pose& extrinsic,
                    std::vector<RayHit>* hits);
  absl::StatusOr<SimulatedScan> Measure(int i, const SensorModel& sensor,
                                        const core::Pose& extrinsic, uint64_t stream);

  SimulationOptions options_;
  std::vector<Person> people_;
  std::vector<MovingRobot> robots_;
  SceneGeometry geometry_;
  std::vector<float> reflectivity_;  // per surface, people last
  std::unique_ptr<Raycaster> raycaster_;
  std::unique_ptr<SensorModel> sensor_;
  core::Pose extrinsic_;
  std::unique_ptr<SensorModel> laser_;  // with planar_laser
  core::Pose laser_extrinsic_;
  std::vector<int64_t> stamps_ns_;
  std::vector<core::Pose> truth_;
  std::vector<core::Pose> odometry_;
  std::unique_ptr<RouteMotion> motion_;
};

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_SIMULATION_H_
