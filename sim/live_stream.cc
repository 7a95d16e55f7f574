#include "sim/live_stream.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <thread>

#include "absl/strings/str_cat.h"
#include "client/client.h"

namespace hybridmap::sim {
namespace {

int64_t WallNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

client::SensorKind KindOf(SensorType type) {
  return type == SensorType::kLms200 ? client::SensorKind::kLidar2dRotating
                                     : client::SensorKind::kTofCamera;
}

}  // namespace

SimulatorScanSource::SimulatorScanSource(std::unique_ptr<Simulator> simulator, std::string name,
                                         bool realtime)
    : simulator_(std::move(simulator)),
      name_(std::move(name)),
      per_frame_(simulator_->has_planar_laser() ? 2 : 1),
      realtime_(realtime) {}

void SimulatorScanSource::ShareClock(int64_t clock_stamp_ns, int64_t wall_ns) {
  start_wall_ns_ = wall_ns + (simulator_->stamp_ns(0) - clock_stamp_ns);
}

int64_t SimulatorScanSource::DueWallNs(size_t index) const {
  const int64_t start = start_wall_ns_.load();
  if (!realtime_ || start == 0 || index >= size()) return 0;
  const int i = static_cast<int>(index) / per_frame_;
  return start + (simulator_->stamp_ns(i) - simulator_->stamp_ns(0));
}

size_t SimulatorScanSource::size() const {
  return static_cast<size_t>(simulator_->num_scans()) * static_cast<size_t>(per_frame_);
}

absl::StatusOr<client::Scan> SimulatorScanSource::Get(size_t index) {
  if (index >= size()) return absl::OutOfRangeError(absl::StrCat(name_, ": no scan ", index));
  const int i = static_cast<int>(index) / per_frame_;
  const bool laser = per_frame_ == 2 && index % 2 == 0;
  if (realtime_) {
    if (start_wall_ns_.load() == 0) {
      start_wall_ns_ = WallNs() - (simulator_->stamp_ns(i) - simulator_->stamp_ns(0));
    }
    const int64_t wait = DueWallNs(index) - WallNs();
    if (wait > 0) std::this_thread::sleep_for(std::chrono::nanoseconds(wait));
  }
  absl::StatusOr<SimulatedScan> simulated = laser ? simulator_->LaserScan(i) : simulator_->Scan(i);
  if (!simulated.ok()) return simulated.status();
  char scan_name[64];
  std::snprintf(scan_name, sizeof(scan_name), "%s/scan_%06d", laser ? "/laser" : "", i + 1);
  if (simulated->cloud.empty()) {
    return absl::FailedPreconditionError(absl::StrCat(name_, scan_name, ": no returns"));
  }
  client::Scan scan;
  scan.stamp_ns = simulated->stamp_ns;
  scan.odom_pose = simulated->odometry;
  scan.extrinsic = laser ? simulator_->laser_extrinsic() : simulator_->extrinsic();
  if (laser) scan.sensor_kind = client::SensorKind::kLidar2dPlanar;
  scan.cloud = std::move(simulated->cloud);
  scan.name = name_ + scan_name;
  return scan;
}

namespace {

// One robot to stream: its source and how it uploads.
struct LiveRobot {
  std::unique_ptr<SimulatorScanSource> source;
  client::SensorKind sensor_kind = client::SensorKind::kLidar2dRotating;
  uint64_t jitter_seed = 0;
  bool own_odom_frame = false;  // its odometry starts at its own origin (OdometryOrigin::kOwn)
};

absl::Status PrepareMap(client::Client& client, const LiveStreamOptions& options) {
  if (options.map_id.empty()) return absl::InvalidArgumentError("a map id is required");
  if (options.create_map) {
    absl::StatusOr<client::MapSummary> created = client.CreateMap(options.map_id, "simulated run");
    if (!created.ok() && created.status().code() != absl::StatusCode::kAlreadyExists) {
      return created.status();
    }
  }
  return absl::OkStatus();
}

// Streams every robot on its own thread to the end (or its failure) into results[k].upload.
void StreamAll(client::Client& client, const LiveStreamOptions& options,
               std::vector<LiveRobot>& robots, std::vector<RobotStreamResult>& results) {
  std::vector<std::thread> threads;
  for (size_t k = 0; k < robots.size(); ++k) {
    threads.emplace_back([&, k] {
      RobotStreamResult& r = results[k];
      client::UploadOptions upload;
      upload.sensor_kind = robots[k].sensor_kind;
      upload.jitter_seed = robots[k].jitter_seed;
      if (options.realtime) {
        const SimulatorScanSource& source = *robots[k].source;
        upload.on_progress = [&source, &r](const client::UploadProgress& progress) {
          const client::RegistrationResult* ack = progress.registration;
          if (ack == nullptr || ack->state != client::ScanState::kRegistered || ack->seq == 0) {
            return;
          }
          const int64_t due = source.DueWallNs(static_cast<size_t>(ack->seq - 1));
          if (due != 0) r.registration_lag_s.push_back(1e-9 * static_cast<double>(WallNs() - due));
        };
      }
      client::ScanUploader uploader(
          client, {options.map_id, r.robot_id, r.session_id, robots[k].own_odom_frame}, upload);
      r.upload = uploader.Run(*robots[k].source);
    });
  }
  for (std::thread& t : threads) t.join();
}

int ThreadsPerRobot(size_t robots) {
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  return static_cast<int>(std::max(1u, cores / static_cast<unsigned>(std::max<size_t>(robots, 1))));
}

}  // namespace

absl::StatusOr<std::vector<RobotStreamResult>> StreamRobots(const Scene& scene,
                                                            const LiveStreamOptions& options) {
  if (options.robots < 1) return absl::InvalidArgumentError("robots must be >= 1");
  client::Client client(client::CreateChannel(options.server));
  if (absl::Status s = PrepareMap(client, options); !s.ok()) return s;
  // Build every robot first so a bad scene or route fails before anything is sent.
  std::vector<LiveRobot> robots;
  std::vector<RobotStreamResult> results(static_cast<size_t>(options.robots));
  const std::string run =
      absl::StrCat(scene.name, "_", SensorTypeName(options.simulation.sensor), "_seed",
                   options.simulation.seed, options.simulation.planar_laser ? "_laser" : "");
  for (int k = 0; k < options.robots; ++k) {
    SimulationOptions sim = options.simulation;
    sim.robot = k;
    sim.num_threads = ThreadsPerRobot(static_cast<size_t>(options.robots));
    absl::StatusOr<std::unique_ptr<Simulator>> simulator = Simulator::Create(scene, sim);
    if (!simulator.ok()) return simulator.status();
    RobotStreamResult& r = results[static_cast<size_t>(k)];
    r.robot_id = absl::StrCat("sim_robot_", k + 1);
    r.session_id = client::MakeSessionId(r.robot_id, run);
    robots.push_back(
        {std::make_unique<SimulatorScanSource>(std::move(*simulator), r.robot_id, options.realtime),
         KindOf(options.simulation.sensor), options.simulation.seed + static_cast<uint64_t>(k) + 1,
         options.simulation.odom_origin == OdometryOrigin::kOwn});
  }
  StreamAll(client, options, robots, results);
  return results;
}

absl::StatusOr<std::vector<RobotStreamResult>> StreamFleet(const Scene& scene,
                                                           const FleetSpec& fleet,
                                                           const LiveStreamOptions& options) {
  client::Client client(client::CreateChannel(options.server));
  if (absl::Status s = PrepareMap(client, options); !s.ok()) return s;
  FleetSpec threaded = fleet;
  for (FleetRobot& robot : threaded.robots) {
    robot.options.num_threads = ThreadsPerRobot(fleet.robots.size());
  }
  absl::StatusOr<std::vector<std::unique_ptr<Simulator>>> sims = CreateFleet(scene, threaded);
  if (!sims.ok()) return sims.status();
  std::vector<LiveRobot> robots;
  std::vector<RobotStreamResult> results(fleet.robots.size());
  const int64_t wall_start_ns = WallNs();
  for (size_t k = 0; k < fleet.robots.size(); ++k) {
    const SimulationOptions& o = fleet.robots[k].options;
    RobotStreamResult& r = results[k];
    r.robot_id = fleet.robots[k].id;
    r.session_id = client::MakeSessionId(
        r.robot_id, absl::StrCat(scene.name, "_fleet_", SensorTypeName(o.sensor), "_seed", o.seed,
                                 o.planar_laser ? "_laser" : ""));
    const int64_t clock_ns = (*sims)[k]->clock_start_ns();
    auto source =
        std::make_unique<SimulatorScanSource>(std::move((*sims)[k]), r.robot_id, options.realtime);
    if (options.realtime) source->ShareClock(clock_ns, wall_start_ns);
    robots.push_back({std::move(source), KindOf(o.sensor), o.seed + k + 1,
                      o.odom_origin == OdometryOrigin::kOwn});
  }
  StreamAll(client, options, robots, results);
  return results;
}

}  // namespace hybridmap::sim
