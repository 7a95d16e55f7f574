#include "sim/fleet.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/file_io.h"
#include "nlohmann/json.hpp"
#include "sim/run_writer.h"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Thrown inside the parser only; turned into INVALID_ARGUMENT at its boundary.
struct FleetError {
  std::string message;
};

[[noreturn]] void Fail(const std::string& where, const std::string& what) {
  throw FleetError{absl::StrCat(where, ": ", what)};
}

void CheckKnownKeys(const json& j, const std::string& where, const std::set<std::string>& known) {
  if (!j.is_object()) Fail(where, "must be an object");
  for (const auto& [key, value] : j.items()) {
    if (!known.count(key)) {
      Fail(where,
           absl::StrCat("unknown key '", key, "' (known: ", absl::StrJoin(known, ", "), ")"));
    }
  }
}

double Number(const json& j, const std::string& where) {
  if (!j.is_number() || !std::isfinite(j.get<double>())) Fail(where, "must be a finite number");
  return j.get<double>();
}

double NonNegative(const json& j, const std::string& where) {
  const double v = Number(j, where);
  if (v < 0.0) Fail(where, "must be >= 0");
  return v;
}

int64_t Integer(const json& j, const std::string& where, int64_t min) {
  if (!j.is_number_integer() || j.get<int64_t>() < min) {
    Fail(where, absl::StrCat("must be an integer >= ", min));
  }
  return j.get<int64_t>();
}

bool Flag(const json& j, const std::string& where) {
  if (!j.is_boolean()) Fail(where, "must be true or false");
  return j.get<bool>();
}

std::string Text(const json& j, const std::string& where) {
  if (!j.is_string() || j.get<std::string>().empty()) Fail(where, "must be a non-empty string");
  return j.get<std::string>();
}

template <typename T>
T Parsed(const absl::StatusOr<T>& value, const std::string& where) {
  if (!value.ok()) Fail(where, std::string(value.status().message()));
  return *value;
}

int64_t SecondsToNs(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

const std::set<std::string> kRobotKeys = {"id",      "route",      "sensor",       "mode",
                                          "stops",   "frames",     "rate_hz",      "speed_m_s",
                                          "start_s", "start_at_m", "reverse",      "length_m",
                                          "seed",    "people",     "planar_laser", "odom_origin"};

// The sensor and mode of robot `j`: its mode if given, else continuous with "frames",
// stop-and-scan with "stops", else by its sensor (lms200: stop-and-scan), else the defaults'.
void ApplySensorAndMode(const json& j, const std::string& where, SimulationOptions* o) {
  if (j.contains("sensor")) {
    o->sensor = Parsed(ParseSensorType(Text(j["sensor"], where + ".sensor")), where + ".sensor");
    o->mode = o->sensor == SensorType::kLms200 ? RunMode::kStopAndScan : RunMode::kContinuous;
  }
  if (j.contains("frames")) o->mode = RunMode::kContinuous;
  if (j.contains("stops")) o->mode = RunMode::kStopAndScan;
  if (j.contains("mode")) {
    const std::string mode = Text(j["mode"], where + ".mode");
    if (mode != "stop-and-scan" && mode != "continuous") {
      Fail(where + ".mode", "must be stop-and-scan or continuous");
    }
    o->mode = mode == "continuous" ? RunMode::kContinuous : RunMode::kStopAndScan;
  }
  if (j.contains("stops")) o->stops = static_cast<int>(Integer(j["stops"], where + ".stops", 1));
  if (j.contains("frames"))
    o->frames = static_cast<int>(Integer(j["frames"], where + ".frames", 1));
  if (j.contains("rate_hz")) o->rate_hz = Number(j["rate_hz"], where + ".rate_hz");
  if (j.contains("planar_laser"))
    o->planar_laser = Flag(j["planar_laser"], where + ".planar_laser");
}

// Robot K of the fleet file, from the command's options `defaults`.
FleetRobot ParseRobot(const json& j, const std::string& where, size_t k,
                      const SimulationOptions& defaults) {
  CheckKnownKeys(j, where, kRobotKeys);
  FleetRobot robot;
  robot.id = j.contains("id") ? Text(j["id"], where + ".id") : absl::StrCat("r", k);
  SimulationOptions& o = robot.options;
  o = defaults;
  o.seed = j.contains("seed") ? static_cast<uint64_t>(Integer(j["seed"], where + ".seed", 0))
                              : defaults.seed + k;
  if (j.contains("route")) o.robot = static_cast<int>(Integer(j["route"], where + ".route", 0));
  ApplySensorAndMode(j, where, &o);
  if (j.contains("speed_m_s")) o.speed_m_s = NonNegative(j["speed_m_s"], where + ".speed_m_s");
  if (j.contains("start_at_m")) o.start_at_m = NonNegative(j["start_at_m"], where + ".start_at_m");
  if (j.contains("length_m")) o.length_m = NonNegative(j["length_m"], where + ".length_m");
  if (j.contains("reverse")) o.reverse = Flag(j["reverse"], where + ".reverse");
  if (j.contains("people")) o.people = Flag(j["people"], where + ".people");
  if (j.contains("odom_origin")) {
    o.odom_origin = Parsed(ParseOdometryOrigin(Text(j["odom_origin"], where + ".odom_origin")),
                           where + ".odom_origin");
  }
  // One clock: the people walk from the fleet's start, a robot starts start_s after it.
  o.clock_start_ns =
      defaults.clock_start_ns != 0 ? defaults.clock_start_ns : defaults.start_stamp_ns;
  if (j.contains("start_s")) {
    o.start_stamp_ns =
        defaults.start_stamp_ns + SecondsToNs(NonNegative(j["start_s"], where + ".start_s"));
  }
  return robot;
}

FleetSpec ParseFleetJson(const json& root, const SimulationOptions& defaults,
                         const std::string& what) {
  CheckKnownKeys(
      root, what,
      {"format", "version", "description", "robot_size_m", "visible_when_parked", "robots"});
  if (root.value("format", "") != kFleetFormat) {
    Fail(what + ".format", absl::StrCat("must be \"", kFleetFormat, "\""));
  }
  if (!root.contains("version") || root["version"] != kFleetFormatVersion) {
    Fail(what + ".version", absl::StrCat("must be ", kFleetFormatVersion));
  }
  FleetSpec fleet;
  if (root.contains("robot_size_m")) {
    const json& size = root["robot_size_m"];
    if (!size.is_array() || size.size() != 3) Fail(what + ".robot_size_m", "must be [x, y, z]");
    for (int i = 0; i < 3; ++i) {
      const std::string where = absl::StrCat(what, ".robot_size_m[", i, "]");
      fleet.robot_size_m[i] = Number(size[static_cast<size_t>(i)], where);
      if (fleet.robot_size_m[i] <= 0.0) Fail(where, "must be > 0");
    }
  }
  if (root.contains("visible_when_parked")) {
    fleet.visible_when_parked = Flag(root["visible_when_parked"], what + ".visible_when_parked");
  }
  if (!root.contains("robots") || !root["robots"].is_array() || root["robots"].empty()) {
    Fail(what + ".robots", "must be a non-empty array");
  }
  std::set<std::string> ids;
  for (size_t k = 0; k < root["robots"].size(); ++k) {
    const std::string where = absl::StrCat(what, ".robots[", k, "]");
    fleet.robots.push_back(ParseRobot(root["robots"][k], where, k, defaults));
    if (!ids.insert(fleet.robots.back().id).second) Fail(where + ".id", "is not unique");
  }
  return fleet;
}

std::vector<std::shared_ptr<const RouteMotion>> Motions(const Scene& scene, const FleetSpec& fleet,
                                                        absl::Status* status) {
  std::vector<std::shared_ptr<const RouteMotion>> motions;
  for (const FleetRobot& robot : fleet.robots) {
    absl::StatusOr<RouteMotion> motion = PlanRouteMotion(scene, robot.options);
    if (!motion.ok()) {
      *status = absl::Status(motion.status().code(),
                             absl::StrCat("robot ", robot.id, ": ", motion.status().message()));
      return {};
    }
    motions.push_back(std::make_shared<const RouteMotion>(*std::move(motion)));
  }
  return motions;
}

// When a run ends: its last motion or its last frame, whichever is later.
int64_t RunEndNs(const SimulationOptions& o, const RouteMotion& motion) {
  int64_t end = motion.knots().back().stamp_ns;
  if (o.mode == RunMode::kContinuous) {
    end = std::max(end, o.start_stamp_ns + SecondsToNs((o.frames - 1) / o.rate_hz));
  }
  return end;
}

// Robot k's simulator, seeing every other robot of the fleet.
absl::StatusOr<std::unique_ptr<Simulator>> CreateRobot(
    const Scene& scene, const FleetSpec& fleet,
    const std::vector<std::shared_ptr<const RouteMotion>>& motions, size_t k) {
  std::vector<MovingRobot> others;
  for (size_t j = 0; j < fleet.robots.size(); ++j) {
    if (j == k) continue;
    MovingRobot other{RobotSurfaceId(fleet.robots[j].id), fleet.robot_size_m, motions[j]};
    if (!fleet.visible_when_parked) {
      other.from_ns = fleet.robots[j].options.start_stamp_ns;
      other.to_ns = RunEndNs(fleet.robots[j].options, *motions[j]);
    }
    others.push_back(std::move(other));
  }
  absl::StatusOr<std::unique_ptr<Simulator>> sim =
      Simulator::Create(scene, fleet.robots[k].options, std::move(others));
  if (!sim.ok()) {
    return absl::Status(sim.status().code(),
                        absl::StrCat("robot ", fleet.robots[k].id, ": ", sim.status().message()));
  }
  return sim;
}

// robots.json of a fleet robot's run: where each other robot was at each of its scans.
std::string RobotsJson(const Simulator& simulator) {
  json array = json::array();
  for (const MovingRobot& robot : simulator.robots()) {
    json track = json::array();
    for (int i = 0; i < simulator.num_scans(); ++i) {
      const Pose2D p = robot.motion->At(simulator.stamp_ns(i));
      track.push_back(
          {{"t_ns", simulator.stamp_ns(i)}, {"x", p.x}, {"y", p.y}, {"yaw", p.yaw_rad}});
    }
    array.push_back({{"id", robot.id},
                     {"size_m", {robot.size_m.x(), robot.size_m.y(), robot.size_m.z()}},
                     {"track", track}});
  }
  return array.dump(1) + "\n";
}

json FleetRobotInfo(const FleetRobot& robot, const Simulator& sim, const std::string& dir) {
  const SimulationOptions& o = robot.options;
  return {{"id", robot.id},
          {"dir", dir},
          {"surface", RobotSurfaceId(robot.id)},
          {"route", o.robot},
          {"sensor", SensorTypeName(o.sensor)},
          {"mode", o.mode == RunMode::kStopAndScan ? "stop_and_scan" : "continuous"},
          {"seed", o.seed},
          {"odom_frame", OdometryOriginName(o.odom_origin)},
          {"start_at_m", o.start_at_m},
          {"reverse", o.reverse},
          {"length_m", o.length_m},
          {"planar_laser", o.planar_laser},
          {"scans", sim.num_scans()},
          {"first_stamp_ns", sim.stamp_ns(0)},
          {"last_stamp_ns", sim.stamp_ns(sim.num_scans() - 1)}};
}

}  // namespace

std::string RobotSurfaceId(const std::string& id) { return "robot:" + id; }

absl::StatusOr<FleetSpec> ParseFleet(const std::string& json_text,
                                     const SimulationOptions& defaults, const std::string& what) {
  const json root = json::parse(json_text, nullptr, /*allow_exceptions=*/false);
  if (root.is_discarded()) return absl::InvalidArgumentError(what + ": not valid JSON");
  try {
    return ParseFleetJson(root, defaults, what);
  } catch (const FleetError& e) {
    return absl::InvalidArgumentError(e.message);
  }
}

absl::StatusOr<FleetSpec> LoadFleet(const std::string& path, const SimulationOptions& defaults) {
  const absl::StatusOr<std::string> text = core::ReadFile(path);
  if (!text.ok()) return absl::NotFoundError(absl::StrCat("cannot read fleet file ", path));
  return ParseFleet(*text, defaults, path);
}

absl::StatusOr<std::vector<std::unique_ptr<Simulator>>> CreateFleet(const Scene& scene,
                                                                    const FleetSpec& fleet) {
  absl::Status status;
  const auto motions = Motions(scene, fleet, &status);
  if (!status.ok()) return status;
  std::vector<std::unique_ptr<Simulator>> sims;
  for (size_t k = 0; k < fleet.robots.size(); ++k) {
    absl::StatusOr<std::unique_ptr<Simulator>> sim = CreateRobot(scene, fleet, motions, k);
    if (!sim.ok()) return sim.status();
    sims.push_back(*std::move(sim));
  }
  return sims;
}

absl::Status WriteFleetRun(const Scene& scene, const FleetSpec& fleet,
                           const std::string& scene_path, const std::string& out_dir) {
  absl::Status status;
  const auto motions = Motions(scene, fleet, &status);
  if (!status.ok()) return status;
  json robots = json::array();
  int64_t clock_start_ns = 0;
  for (size_t k = 0; k < fleet.robots.size(); ++k) {
    absl::StatusOr<std::unique_ptr<Simulator>> sim = CreateRobot(scene, fleet, motions, k);
    if (!sim.ok()) return sim.status();
    const std::string dir = absl::StrCat("robot_", k);
    const fs::path path = fs::path(out_dir) / dir;
    if (absl::Status s = WriteRun(**sim, fleet.robots[k].options, scene_path, path.string());
        !s.ok()) {
      return s;
    }
    if (absl::Status s = WriteTextFile((path / "robots.json").string(), RobotsJson(**sim)); !s.ok())
      return s;
    robots.push_back(FleetRobotInfo(fleet.robots[k], **sim, dir));
    clock_start_ns = (*sim)->clock_start_ns();
  }
  const json info = {
      {"format", "hybridmap.fleet_run"},
      {"version", 1},
      {"scene", fs::path(scene_path).filename().string()},
      {"clock_start_ns", clock_start_ns},
      {"robot_size_m", {fleet.robot_size_m.x(), fleet.robot_size_m.y(), fleet.robot_size_m.z()}},
      {"robots", robots}};
  return WriteTextFile((fs::path(out_dir) / "fleet.json").string(), info.dump(2) + "\n");
}

}  // namespace hybridmap::sim
