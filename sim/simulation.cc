#include "sim/simulation.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "absl/strings/str_cat.h"

namespace hybridmap::sim {
namespace {

// Distinct seeds per purpose, robot and scan, mixed through std::seed_seq.
constexpr uint64_t kOdometryStream = 0x6f646f6dULL;  // "odom"
constexpr uint64_t kScanStream = 0x7363616eULL;      // "scan"
constexpr uint64_t kLaserStream = 0x6c617372ULL;     // "lasr"

uint64_t MixSeed(uint64_t seed, uint64_t stream, uint64_t a, uint64_t b = 0) {
  std::seed_seq seq{static_cast<uint32_t>(seed),    static_cast<uint32_t>(seed >> 32),
                    static_cast<uint32_t>(stream),  static_cast<uint32_t>(a),
                    static_cast<uint32_t>(a >> 32), static_cast<uint32_t>(b),
                    static_cast<uint32_t>(b >> 32)};
  uint32_t out[2];
  seq.generate(out, out + 2);
  return (static_cast<uint64_t>(out[0]) << 32) | out[1];
}

// Where a fleet robot's box goes while it is not seen: a point this far below the floor.
constexpr float kAbsentRobotDepthM = 1.0e4f;

int64_t SecondsToNs(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

// The route robot `options.robot` drives (0: robot.path, k: extra_paths[(k-1) mod n]), reversed
// with options.reverse.
absl::StatusOr<std::vector<Eigen::Vector2d>> RobotRoute(const Scene& scene,
                                                        const SimulationOptions& options) {
  std::vector<Eigen::Vector2d> route = scene.robot_path;
  if (options.robot > 0) {
    if (scene.extra_robot_paths.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat("robot ", options.robot, ": the scene has no robot.extra_paths"));
    }
    route = scene.extra_robot_paths[static_cast<size_t>(options.robot - 1) %
                                    scene.extra_robot_paths.size()];
  }
  if (options.reverse) std::reverse(route.begin(), route.end());
  return route;
}

// Where on `path` the run starts (s0) and how much of it it covers.
absl::Status RoutePart(const PathFollower& path, const SimulationOptions& options, double* s0,
                       double* length) {
  const double total = path.length_m();
  *s0 = options.start_at_m;
  if (!(*s0 >= 0.0) || (*s0 >= total && *s0 > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("start_at_m must be in [0, ", total, ") (the route's length), got ", *s0));
  }
  if (!(options.length_m >= 0.0)) return absl::InvalidArgumentError("length_m must be >= 0");
  *length = options.length_m > 0.0 ? std::min(options.length_m, total - *s0) : total - *s0;
  return absl::OkStatus();
}

// The arc length (from s0, over `length`) and time (s from the run's start) of every scan, and
// the knots of the robot's motion (stamps from options.start_stamp_ns): stop-and-scan drives
// at stop_speed_m_s and stands scan_duration_s at each stop (its scan stamped on arrival);
// continuous drives at one speed, covering `length` in the run unless speed_m_s is given.
void PlanScans(const SimulationOptions& options, double s0, double length,
               std::vector<double>* s_of_scan, std::vector<double>* t_of_scan,
               std::vector<RouteMotion::Knot>* knots) {
  const auto stamp = [&](double t) { return options.start_stamp_ns + SecondsToNs(t); };
  if (options.mode == RunMode::kStopAndScan) {
    for (int i = 0; i < options.stops; ++i) {
      const double s = s0 + (options.stops == 1 ? 0.0 : length * i / (options.stops - 1));
      const double t = (s - s0) / options.stop_speed_m_s + i * options.scan_duration_s;
      s_of_scan->push_back(s);
      t_of_scan->push_back(t);
      knots->push_back({stamp(t), s});
      knots->push_back({stamp(t + options.scan_duration_s), s});
    }
    return;
  }
  const double duration = options.frames / options.rate_hz;
  const double speed = options.speed_m_s > 0.0
                           ? options.speed_m_s
                           : std::min(kMaxContinuousSpeedMS,
                                      length / std::max(duration - 1.0 / options.rate_hz, 1e-9));
  for (int i = 0; i < options.frames; ++i) {
    const double t = i / options.rate_hz;
    s_of_scan->push_back(s0 + std::min(length, speed * t));
    t_of_scan->push_back(t);
  }
  // Driving until the route's part is covered or the last frame, whichever comes first.
  knots->push_back({stamp(0.0), s0});
  const double t_end = speed > 0.0 ? std::min(length / speed, t_of_scan->back()) : 0.0;
  if (t_end > 0.0) knots->push_back({stamp(t_end), s0 + std::min(length, speed * t_end)});
}

}  // namespace

absl::StatusOr<SensorType> ParseSensorType(const std::string& name) {
  if (name == "lms200") return SensorType::kLms200;
  if (name == "sr4000") return SensorType::kSr4000;
  return absl::InvalidArgumentError(absl::StrCat("unknown sensor '", name, "' (lms200 | sr4000)"));
}

std::string SensorTypeName(SensorType type) {
  return type == SensorType::kLms200 ? "lms200" : "sr4000";
}

absl::StatusOr<OdometryOrigin> ParseOdometryOrigin(const std::string& name) {
  if (name == "map") return OdometryOrigin::kMap;
  if (name == "own") return OdometryOrigin::kOwn;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown odometry origin '", name, "' (map | own)"));
}

std::string OdometryOriginName(OdometryOrigin origin) {
  return origin == OdometryOrigin::kMap ? "map" : "own";
}

absl::StatusOr<std::unique_ptr<Simulator>> Simulator::Create(const Scene& scene,
                                                             const SimulationOptions& options,
                                                             std::vector<MovingRobot> robots) {
  if (options.mode == RunMode::kStopAndScan && options.stops < 1) {
    return absl::InvalidArgumentError("stops must be >= 1");
  }
  if (options.mode == RunMode::kContinuous && options.frames < 1) {
    return absl::InvalidArgumentError("frames must be >= 1");
  }
  if (!(options.keyframe_spacing_m >= 0.0) || !(options.keyframe_spacing_rad >= 0.0)) {
    return absl::InvalidArgumentError("keyframe spacing must be >= 0 (0: every frame)");
  }
  if (options.rate_hz < 10.0 || options.rate_hz > 30.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("rate_hz must be in [10, 30], got ", options.rate_hz));
  }
  if (options.robot < 0) return absl::InvalidArgumentError("robot must be >= 0");
  const OdometryOptions& odo = options.odometry;
  if (options.odom_origin == OdometryOrigin::kOwn &&
      (odo.start_offset_x_m != 0.0 || odo.start_offset_y_m != 0.0 ||
       odo.start_offset_yaw_rad != 0.0)) {
    return absl::InvalidArgumentError(
        "an odometry start offset is for a map origin (the own origin starts at identity)");
  }
  std::unique_ptr<Simulator> sim(new Simulator());
  sim->options_ = options;
  absl::StatusOr<SceneGeometry> geometry = BuildSceneGeometry(scene);
  if (!geometry.ok()) return geometry.status();
  sim->geometry_ = std::move(*geometry);
  if (options.people) sim->people_ = scene.people;
  for (const MovingRobot& r : robots) {
    if (r.motion == nullptr) return absl::InvalidArgumentError(absl::StrCat(r.id, ": no motion"));
  }
  sim->robots_ = std::move(robots);
  std::vector<const TriangleMesh*> meshes;
  for (const Surface& s : sim->geometry_.surfaces) {
    meshes.push_back(&s.mesh);
    sim->reflectivity_.push_back(s.reflectivity);
  }
  for (size_t i = 0; i < sim->people_.size(); ++i)
    sim->reflectivity_.push_back(SurfaceReflectivity{}.person);
  for (size_t i = 0; i < sim->robots_.size(); ++i)
    sim->reflectivity_.push_back(SurfaceReflectivity{}.robot);
  absl::StatusOr<std::unique_ptr<Raycaster>> raycaster = Raycaster::Create(
      meshes, static_cast<int>(sim->people_.size() + sim->robots_.size()), options.num_threads);
  if (!raycaster.ok()) return raycaster.status();
  sim->raycaster_ = std::move(*raycaster);
  sim->sensor_ = options.sensor == SensorType::kLms200 ? MakeLms200(options.lms200)
                                                       : MakeSr4000(options.sr4000);
  sim->extrinsic_ = sim->sensor_->default_extrinsic();
  if (options.planar_laser) {
    if (options.mode != RunMode::kContinuous) {
      return absl::InvalidArgumentError("the planar laser is for continuous runs");
    }
    sim->laser_ = MakeLms200(options.planar_laser_options);
    sim->laser_extrinsic_ = PlanarLaserExtrinsic();
  }
  if (absl::Status s = sim->PlanTrajectory(scene); !s.ok()) return s;
  return sim;
}

absl::StatusOr<RouteMotion> PlanRouteMotion(const Scene& scene, const SimulationOptions& options) {
  absl::StatusOr<std::vector<Eigen::Vector2d>> route = RobotRoute(scene, options);
  if (!route.ok()) return route.status();
  PathFollower path(*std::move(route));
  double s0 = 0.0, length = 0.0;
  if (absl::Status s = RoutePart(path, options, &s0, &length); !s.ok()) return s;
  std::vector<double> s_of_scan, t_of_scan;
  std::vector<RouteMotion::Knot> knots;
  PlanScans(options, s0, length, &s_of_scan, &t_of_scan, &knots);
  return RouteMotion(std::move(path), std::move(knots));
}

TriangleMesh RobotMesh(const MovingRobot& robot, const Pose2D& pose, int64_t stamp_ns) {
  const Eigen::Vector3f half = 0.5f * robot.size_m.cast<float>();
  TriangleMesh box, mesh;
  box.AddBox(Eigen::Vector3f(-half.x(), -half.y(), 0.0f),
             Eigen::Vector3f(half.x(), half.y(), 2.0f * half.z()));
  mesh.Append(box, pose.To3D().ToIsometry().cast<float>());
  if (stamp_ns < robot.from_ns || stamp_ns > robot.to_ns) {
    // The same vertex count (Raycaster::UpdateDynamic), sunk far below the floor out of range.
    // Still a box, where the robot stands: robots collapsed onto one point (two robots whose
    // runs ended before a third's) made Embree's two-level BVH build fail an assertion
    // (heuristic_openmerge_array.h: `diag[dim] > 0`) and abort the simulator.
    for (Eigen::Vector3f& v : mesh.vertices) v.z() -= kAbsentRobotDepthM;
  }
  return mesh;
}

absl::Status Simulator::PlanTrajectory(const Scene& scene) {
  absl::StatusOr<std::vector<Eigen::Vector2d>> route = RobotRoute(scene, options_);
  if (!route.ok()) return route.status();
  const PathFollower path(*std::move(route));
  double s0 = 0.0, length = 0.0;
  if (absl::Status s = RoutePart(path, options_, &s0, &length); !s.ok()) return s;
  std::vector<double> s_of_scan, t_of_scan;  // arc length and time of every scan
  std::vector<RouteMotion::Knot> knots;
  PlanScans(options_, s0, length, &s_of_scan, &t_of_scan, &knots);
  OdometrySimulator odometry(
      options_.odometry, options_.odom_origin == OdometryOrigin::kOwn ? Pose2D{} : path.At(s0),
      MixSeed(options_.seed, kOdometryStream, static_cast<uint64_t>(options_.robot)));
  double s_done = s0;
  Pose2D previous = path.At(s0);
  for (size_t i = 0; i < s_of_scan.size(); ++i) {
    // Integrate odometry along the route in small steps up to this scan.
    while (s_done < s_of_scan[i]) {
      s_done = std::min(s_of_scan[i], s_done + kOdometryStepM);
      const Pose2D now = path.At(s_done);
      odometry.Step(previous, now);
      previous = now;
    }
    truth_.push_back(path.At(s_of_scan[i]).To3D());
    odometry_.push_back(odometry.pose().To3D());
    stamps_ns_.push_back(options_.start_stamp_ns + SecondsToNs(t_of_scan[i]));
  }
  motion_ = std::make_unique<RouteMotion>(path, std::move(knots));
  if (options_.mode == RunMode::kContinuous &&
      (options_.keyframe_spacing_m > 0.0 || options_.keyframe_spacing_rad > 0.0)) {
    KeepKeyframes();
  }
  return absl::OkStatus();
}

void Simulator::KeepKeyframes() {
  std::vector<core::Pose> truth, odometry;
  std::vector<int64_t> stamps;
  for (size_t i = 0; i < odometry_.size(); ++i) {
    if (!odometry.empty()) {
      const core::Pose motion = odometry.back().Inverse() * odometry_[i];
      const bool far = options_.keyframe_spacing_m > 0.0 &&
                       motion.translation.head<2>().norm() >= options_.keyframe_spacing_m;
      const bool turned =
          options_.keyframe_spacing_rad > 0.0 &&
          Eigen::AngleAxisd(motion.rotation).angle() >= options_.keyframe_spacing_rad;
      if (!far && !turned) continue;
    }
    truth.push_back(truth_[i]);
    odometry.push_back(odometry_[i]);
    stamps.push_back(stamps_ns_[i]);
  }
  truth_ = std::move(truth);
  odometry_ = std::move(odometry);
  stamps_ns_ = std::move(stamps);
}

std::vector<std::string> Simulator::surface_ids() const {
  std::vector<std::string> ids;
  for (const Surface& s : geometry_.surfaces) ids.push_back(s.id);
  for (const Person& p : people_) ids.push_back(p.id);
  for (const MovingRobot& r : robots_) ids.push_back(r.id);
  return ids;
}

absl::Status Simulator::CastScan(int i, std::vector<RayHit>* hits) {
  return Cast(i, *sensor_, extrinsic_, hits);
}

absl::Status Simulator::Cast(int i, const SensorModel& sensor, const core::Pose& extrinsic,
                             std::vector<RayHit>* hits) {
  if (i < 0 || i >= num_scans()) return absl::OutOfRangeError(absl::StrCat("no scan ", i));
  const double t = time_s(i);
  for (size_t p = 0; p < people_.size(); ++p) {
    const TriangleMesh mesh = PersonMesh(people_[p], PersonPosition(people_[p], t));
    if (absl::Status s = raycaster_->UpdateDynamic(static_cast<int>(p), mesh); !s.ok()) return s;
  }
  for (size_t r = 0; r < robots_.size(); ++r) {
    const TriangleMesh mesh =
        RobotMesh(robots_[r], robots_[r].motion->At(stamp_ns(i)), stamp_ns(i));
    if (absl::Status s = raycaster_->UpdateDynamic(static_cast<int>(people_.size() + r), mesh);
        !s.ok()) {
      return s;
    }
  }
  const core::Pose map_from_sensor = truth_[static_cast<size_t>(i)] * extrinsic;
  raycaster_->Cast(map_from_sensor.ToIsometry().cast<float>(), sensor.directions(),
                   sensor.trace_range_m(), hits);
  return absl::OkStatus();
}

absl::StatusOr<SimulatedScan> Simulator::Measure(int i, const SensorModel& sensor,
                                                 const core::Pose& extrinsic, uint64_t stream) {
  std::vector<RayHit> hits;
  if (absl::Status s = Cast(i, sensor, extrinsic, &hits); !s.ok()) return s;
  std::mt19937_64 rng(MixSeed(options_.seed, stream, static_cast<uint64_t>(options_.robot),
                              static_cast<uint64_t>(i)));
  SimulatedScan scan;
  scan.index = i;
  scan.stamp_ns = stamps_ns_[static_cast<size_t>(i)];
  scan.truth = truth_[static_cast<size_t>(i)];
  scan.odometry = odometry_[static_cast<size_t>(i)];
  scan.cloud = sensor.Measure(hits, reflectivity_, &rng, &scan.labels);
  return scan;
}

Lms200Options SimulationOptions::PlanarLaserDefaults() {
  Lms200Options o;  // a SICK LMS200 in its 30 m cm mode, σ 1 cm, not rotated: one fan
  o.rotation_deg = 0.0;
  return o;
}

core::Pose PlanarLaserExtrinsic() {
  core::Pose p;
  p.translation = Eigen::Vector3d(0.2, 0.0, 0.3);
  p.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(-M_PI / 2.0, Eigen::Vector3d::UnitX()));
  return p;
}

absl::StatusOr<SimulatedScan> Simulator::LaserScan(int i) {
  if (laser_ == nullptr) return absl::FailedPreconditionError("the run has no planar laser");
  return Measure(i, *laser_, laser_extrinsic_, kLaserStream);
}

absl::StatusOr<SimulatedScan> Simulator::Scan(int i) {
  return Measure(i, *sensor_, extrinsic_, kScanStream);
}

}  // namespace hybridmap::sim
