#include "sim/sim_commands.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/data_dirs.h"
#include "core/stats.h"
#include "sim/fleet.h"
#include "sim/furniture_catalog.h"
#include "sim/live_stream.h"
#include "sim/model_library.h"
#include "sim/model_signatures.h"
#include "sim/run_writer.h"
#include "sim/scene.h"
#include "sim/simulation.h"
#include "spdlog/spdlog.h"

namespace hybridmap::sim {

void AddLibraryCommand(CLI::App& app) {
  CLI::App* library = app.add_subcommand("library", "The furniture library");
  library->require_subcommand(1);
  CLI::App* build = library->add_subcommand(
      "build", "Generate the furniture library (and distractors) from a Sweet Home 3D catalog");
  auto options = std::make_shared<LibraryBuildOptions>();
  options->catalog_path = kDefaultCatalogPath;
  options->out_dir = "models";
  build->add_option("--catalog", options->catalog_path, "Sweet Home 3D catalog (.sh3f)")
      ->capture_default_str();
  build->add_option("--out", options->out_dir, "output directory")->capture_default_str();
  build->callback([options] {
    absl::StatusOr<std::vector<ModelInfo>> models = BuildLibrary(*options);
    if (!models.ok()) throw CLI::RuntimeError(std::string(models.status().message()), 1);
    size_t in_library = 0;
    for (const ModelInfo& m : *models) in_library += m.in_library ? 1 : 0;
    spdlog::info("wrote {} library models and {} distractors to {}", in_library,
                 models->size() - in_library, options->out_dir);
    absl::StatusOr<int> signatures = WriteLibrarySignatures(options->out_dir, options->out_dir);
    if (!signatures.ok()) throw CLI::RuntimeError(std::string(signatures.status().message()), 1);
    spdlog::info("wrote the VFH view signatures of {} models", *signatures);
  });
  CLI::App* signatures = library->add_subcommand(
      "signatures", "Recompute the VFH view signatures (<id>.vfh) of a library's models");
  auto models_dir = std::make_shared<std::string>("models");
  signatures->add_option("--models", *models_dir, "library directory")->capture_default_str();
  signatures->callback([models_dir] {
    absl::StatusOr<int> n = WriteLibrarySignatures(*models_dir, *models_dir);
    if (!n.ok()) throw CLI::RuntimeError(std::string(n.status().message()), 1);
    spdlog::info("wrote the VFH view signatures of {} models to {}", *n, *models_dir);
  });
}

namespace {

// The lab of the scenes directory found (core/data_dirs.h); empty when there is none.
std::string DefaultScene() {
  const std::string dir = core::FindScenesDir();
  return dir.empty() ? std::string() : dir + "/lab.json";
}

struct SimulateArgs {
  std::string scene = DefaultScene();
  std::string sensor = "lms200";
  std::string mode;  // empty: by sensor
  std::string out;
  std::string low_amplitude = "noise";
  std::string server;
  std::string map_id = "sim";
  bool create_map = false;
  bool realtime = false;
  int robots = 1;
  bool mm_mode = false;
  double yaw_drift_deg_per_m = 1.0;
  std::string start_offset;  // "dx,dy,dyaw_deg", empty: none
  std::string odom_origin = "map";
  std::string fleet;                      // --fleet FILE: several robots on one clock
  std::string keyframes;                  // "metres,degrees", empty: every frame
  double mixed_pixel_probability = -1.0;  // < 0: each sensor's default
  SimulationOptions options;
};

// `n` comma-separated numbers of `text` into `out`; false unless there are exactly n.
bool ParseNumbers(const std::string& text, size_t n, double* out) {
  const std::vector<std::string> parts = absl::StrSplit(text, ',');
  if (parts.size() != n) return false;
  for (size_t i = 0; i < n; ++i) {
    if (!absl::SimpleAtod(parts[i], &out[i])) return false;
  }
  return true;
}

// Logs each robot's upload; the first failure is the result.
absl::Status ReportLive(const absl::StatusOr<std::vector<RobotStreamResult>>& results) {
  if (!results.ok()) return results.status();
  absl::Status first_error;
  for (const RobotStreamResult& r : *results) {
    const client::UploadSummary& s = r.upload.summary;
    if (r.upload.status.ok()) {
      spdlog::info("{} session {}: {} of {} scans stored ({} bytes, {} retries)", r.robot_id,
                   r.session_id, s.acked + s.skipped_by_resume, s.total, s.bytes_acked, s.retries);
      if (!r.registration_lag_s.empty()) {
        const std::vector<double>& lag = r.registration_lag_s;
        spdlog::info(
            "{} registration lag: {} of {} scans registered, p50 {:.3f} s, p99 {:.3f} s, max "
            "{:.3f} "
            "s",
            r.robot_id, lag.size(), s.total, core::Median(lag), core::Percentile(lag, 0.99),
            *std::max_element(lag.begin(), lag.end()));
      }
    } else {
      spdlog::error("{} session {}: failed at seq {}: {}", r.robot_id, r.session_id,
                    r.upload.failed_seq, std::string(r.upload.status.message()));
      if (first_error.ok()) first_error = r.upload.status;
    }
  }
  return first_error;
}

LiveStreamOptions LiveOptions(const SimulateArgs& args) {
  LiveStreamOptions live;
  live.server = args.server;
  live.map_id = args.map_id;
  live.create_map = args.create_map;
  live.robots = args.robots;
  live.realtime = args.realtime;
  live.simulation = args.options;
  return live;
}

absl::Status RunLive(const SimulateArgs& args, const Scene& scene) {
  spdlog::info("streaming {} simulated robot(s) ({}) in scene '{}' to {} map '{}'", args.robots,
               args.sensor, scene.name, args.server, args.map_id);
  return ReportLive(StreamRobots(scene, LiveOptions(args)));
}

// --fleet FILE: DIR/robot_K/ per robot of the file and DIR/fleet.json, or with --server each
// robot in its own session.
absl::Status RunFleet(const SimulateArgs& args, const Scene& scene) {
  absl::StatusOr<FleetSpec> fleet = LoadFleet(args.fleet, args.options);
  if (!fleet.ok()) return fleet.status();
  if (!args.server.empty()) {
    spdlog::info("streaming a fleet of {} robots in scene '{}' to {} map '{}'",
                 fleet->robots.size(), scene.name, args.server, args.map_id);
    return ReportLive(StreamFleet(scene, *fleet, LiveOptions(args)));
  }
  spdlog::info("simulating a fleet of {} robots in scene '{}' into {}", fleet->robots.size(),
               scene.name, args.out);
  return WriteFleetRun(scene, *fleet, args.scene, args.out);
}

// The sensor, its mode and its model's options of `args` into args.options.
absl::Status ApplySensorArgs(SimulateArgs& args, bool stops_given, bool frames_given) {
  absl::StatusOr<SensorType> sensor = ParseSensorType(args.sensor);
  if (!sensor.ok()) return sensor.status();
  SimulationOptions& o = args.options;
  o.sensor = *sensor;
  if (args.mode.empty()) {
    o.mode = frames_given ? RunMode::kContinuous
             : stops_given
                 ? RunMode::kStopAndScan
                 : (o.sensor == SensorType::kLms200 ? RunMode::kStopAndScan : RunMode::kContinuous);
  } else if (args.mode == "stop-and-scan") {
    o.mode = RunMode::kStopAndScan;
  } else if (args.mode == "continuous") {
    o.mode = RunMode::kContinuous;
  } else {
    return absl::InvalidArgumentError("--mode must be stop-and-scan or continuous");
  }
  if (args.mm_mode) {
    const Lms200Options mm = Lms200Options::MmMode();
    o.lms200.max_range_m = mm.max_range_m;
    o.lms200.sigma_m = mm.sigma_m;
    o.lms200.resolution_m = mm.resolution_m;
  }
  if (args.low_amplitude == "drop") {
    o.sr4000.low_amplitude = LowAmplitudeMode::kDrop;
  } else if (args.low_amplitude != "noise") {
    return absl::InvalidArgumentError("--low-amplitude must be drop or noise");
  }
  if (args.mixed_pixel_probability >= 0.0) {
    o.lms200.mixed_pixel_probability = args.mixed_pixel_probability;
    o.sr4000.mixed_pixel_probability = args.mixed_pixel_probability;
  }
  return absl::OkStatus();
}

// The odometry's and the route's options of `args` into args.options.
absl::Status ApplyMotionArgs(SimulateArgs& args) {
  SimulationOptions& o = args.options;
  o.odometry.yaw_drift_rad_per_m = args.yaw_drift_deg_per_m * M_PI / 180.0;
  if (!args.start_offset.empty()) {
    double v[3] = {0.0, 0.0, 0.0};
    if (!ParseNumbers(args.start_offset, 3, v)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--odom-start-offset: expected DX,DY,DYAW_DEG (metres, metres, degrees), got \"",
          args.start_offset, "\""));
    }
    o.odometry.start_offset_x_m = v[0];
    o.odometry.start_offset_y_m = v[1];
    o.odometry.start_offset_yaw_rad = v[2] * M_PI / 180.0;
  }
  absl::StatusOr<OdometryOrigin> origin = ParseOdometryOrigin(args.odom_origin);
  if (!origin.ok()) return origin.status();
  o.odom_origin = *origin;
  if (!args.keyframes.empty()) {
    double v[2] = {0.0, 0.0};  // metres, degrees
    if (!ParseNumbers(args.keyframes, 2, v) || !(v[0] >= 0.0) || !(v[1] >= 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--keyframes: expected METRES,DEGREES (both >= 0), got \"", args.keyframes, "\""));
    }
    o.keyframe_spacing_m = v[0];
    o.keyframe_spacing_rad = v[1] * M_PI / 180.0;
  }
  return absl::OkStatus();
}

absl::Status RunSimulate(SimulateArgs& args, bool stops_given, bool frames_given) {
  if (absl::Status s = ApplySensorArgs(args, stops_given, frames_given); !s.ok()) return s;
  if (absl::Status s = ApplyMotionArgs(args); !s.ok()) return s;
  const SimulationOptions& o = args.options;
  if (args.scene.empty()) {
    return absl::NotFoundError(
        absl::StrCat("simulate: no --scene given and no scenes directory found (looked in ",
                     absl::StrJoin(core::ScenesDirCandidates(), ", "), "; set $",
                     core::kDataDirEnvVar, " or install with cmake --install)"));
  }
  absl::StatusOr<Scene> scene = LoadScene(args.scene);
  if (!scene.ok()) {
    return absl::Status(scene.status().code(),
                        absl::StrCat("simulate: --scene: ", scene.status().message()));
  }
  if (args.server.empty() && args.out.empty()) {
    return absl::InvalidArgumentError("--out DIR (or --server ADDR) is required");
  }
  if (!args.fleet.empty()) return RunFleet(args, *scene);
  if (!args.server.empty()) return RunLive(args, *scene);
  absl::StatusOr<std::unique_ptr<Simulator>> simulator = Simulator::Create(*scene, o);
  if (!simulator.ok()) return simulator.status();
  spdlog::info("simulating {} scans ({}, {}) in scene '{}' into {}", (*simulator)->num_scans(),
               args.sensor, o.mode == RunMode::kStopAndScan ? "stop-and-scan" : "continuous",
               scene->name, args.out);
  return WriteRun(**simulator, o, args.scene, args.out);
}

// --robot, --start-at, --reverse, --length: which route and which part of it.
void AddRouteOptions(CLI::App* cmd, SimulationOptions& o) {
  cmd->add_option("--robot", o.robot, "which route of the scene (0: robot.path)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--start-at", o.start_at_m,
                  "start this many metres along the route (from its end with --reverse)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--reverse", o.reverse, "drive the route backwards, from its end");
  cmd->add_option("--length", o.length_m,
                  "cover only this many metres of the route from the start (0: to its end)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
}

// --odom-*: the odometry's error model and origin.
void AddOdometryOptions(CLI::App* cmd, SimulateArgs& a) {
  SimulationOptions& o = a.options;
  cmd->add_option("--odom-scale-error", o.odometry.scale_error, "odometry scale error (fraction)")
      ->capture_default_str();
  cmd->add_option("--odom-yaw-drift", a.yaw_drift_deg_per_m, "odometry yaw drift, deg/m")
      ->capture_default_str();
  cmd->add_option("--odom-slip-every", o.odometry.slip_every_m,
                  "odometry: a wheel slip (10 cm, 3°) on average every this many metres (0: none)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--odom-start-offset", a.start_offset,
                  "odometry starts off the true start by DX,DY,DYAW_DEG (the start's frame)");
  cmd->add_option("--odom-origin", a.odom_origin,
                  "map: odometry starts at the true start (the map frame); own: at the robot's "
                  "own origin (identity), as a robot that boots not knowing where it is")
      ->check(CLI::IsMember({"map", "own"}))
      ->capture_default_str();
}

}  // namespace

void AddSimulateCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand(
      "simulate", "Simulate a robot run in a scene and write it as an upload directory");
  auto args = std::make_shared<SimulateArgs>();
  SimulationOptions& o = args->options;
  cmd->add_option("--scene", args->scene, "scene file (docs/simulator.md)")->capture_default_str();
  cmd->add_option("--sensor", args->sensor, "lms200 | sr4000")
      ->check(CLI::IsMember({"lms200", "sr4000"}))
      ->capture_default_str();
  cmd->add_option("--out", args->out, "output directory (without --server)");
  cmd->add_option("--fleet", args->fleet,
                  "several robots on one clock, each seeing the others (a fleet file, "
                  "docs/simulator.md): DIR/robot_K/ per robot and DIR/fleet.json, or with "
                  "--server one session per robot");
  cmd->add_option("--server", args->server, "stream live to this hybridmapd (host:port) instead");
  cmd->add_option("--robots", args->robots, "--server: simulated robots, one session each")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--map", args->map_id, "--server: map to stream into")->capture_default_str();
  cmd->add_flag("--create-map", args->create_map, "--server: create the map first");
  cmd->add_flag("--realtime", args->realtime, "--server: send scans at their time stamps");
  cmd->add_option("--seed", o.seed, "random seed (same seed, same bytes)")->capture_default_str();
  CLI::Option* stops = cmd->add_option("--stops", o.stops, "stop-and-scan: number of stops")
                           ->check(CLI::PositiveNumber)
                           ->capture_default_str();
  CLI::Option* frames =
      cmd->add_option("--frames", o.frames,
                      "continuous: number of frames (of the stream, before --keyframes)")
          ->check(CLI::PositiveNumber)
          ->capture_default_str();
  cmd->add_option("--mode", args->mode,
                  "stop-and-scan | continuous (default: lms200 stop-and-scan, sr4000 continuous)");
  cmd->add_option("--rate", o.rate_hz, "continuous: frame rate, Hz")
      ->check(CLI::Range(10.0, 30.0))
      ->capture_default_str();
  cmd->add_option("--speed", o.speed_m_s, "continuous: speed, m/s (0: cover the route)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--people", o.people, "move the scene's people");
  cmd->add_option("--keyframes", args->keyframes,
                  "continuous: keep only keyframes, a frame per METRES,DEGREES of odometry motion "
                  "(e.g. 1,30), as a robot that sends keyframes instead of a stream does");
  cmd->add_flag("--planar-laser", o.planar_laser,
                "continuous: add a horizontal 2D laser (180°, 30 m) as the robot's pose sensor; "
                "its scans go to DIR/laser/ (with --server: into each robot's session, "
                "interleaved)");
  cmd->add_flag("--mm-mode", args->mm_mode, "lms200: 8 m mm mode instead of the 30 m cm mode");
  cmd->add_option("--low-amplitude", args->low_amplitude, "sr4000: drop | noise")
      ->capture_default_str();
  cmd->add_option("--mixed-pixel-probability", args->mixed_pixel_probability,
                  "chance that a ray at a depth edge returns a range between the two surfaces "
                  "(default: the sensor's, 0.5)")
      ->check(CLI::Range(0.0, 1.0));
  AddRouteOptions(cmd, o);
  AddOdometryOptions(cmd, *args);
  cmd->add_option("--threads", o.num_threads, "ray casting threads (0: all cores)")
      ->capture_default_str();
  cmd->callback([args, stops, frames] {
    if (absl::Status s = RunSimulate(*args, stops->count() > 0, frames->count() > 0); !s.ok()) {
      throw CLI::RuntimeError(std::string(s.message()), 1);
    }
  });
}

}  // namespace hybridmap::sim
