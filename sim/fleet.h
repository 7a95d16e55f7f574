// A fleet on one map: several simulated robots in one scene on one clock, each seeing the others
// as moving boxes (`hybridmap simulate --fleet FILE --out DIR`). The fleet file (JSON, format in
// docs/simulator.md) lists the robots; what it does not say comes from the command's options.
//
// Determinism: a robot's run depends only on (scene, fleet, defaults); robots are simulated one
// after another, each with every ray casting thread.
#ifndef HYBRIDMAP_SIM_FLEET_H_
#define HYBRIDMAP_SIM_FLEET_H_

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/scene.h"
#include "sim/simulation.h"

namespace hybridmap::sim {

inline constexpr char kFleetFormat[] = "hybridmap.fleet";
inline constexpr int kFleetFormatVersion = 1;

struct FleetRobot {
  std::string id;  // "r0", "r1", ... unless the file names it; its surface is "robot:<id>"
  SimulationOptions options;
};

struct FleetSpec {
  Eigen::Vector3d robot_size_m = Eigen::Vector3d(0.5, 0.5, 1.0);  // each robot's box
  // Before its run a robot is parked at its start, after it at its end; seen there only with
  // this (else it is seen from its first stamp to the end of its run).
  bool visible_when_parked = false;
  std::vector<FleetRobot> robots;
};

// Parses a fleet file. Each robot starts from `defaults` (the command's options); robot K's seed
// is defaults.seed + K unless given; its clock starts start_s after defaults.start_stamp_ns, the
// fleet's shared clock (the people's too). INVALID_ARGUMENT names the key (unknown keys are
// errors).
absl::StatusOr<FleetSpec> ParseFleet(const std::string& json_text,
                                     const SimulationOptions& defaults,
                                     const std::string& what = "fleet");
absl::StatusOr<FleetSpec> LoadFleet(const std::string& path, const SimulationOptions& defaults);

// "robot:<id>": the surface id (labels/surfaces.json) of a fleet robot's box.
std::string RobotSurfaceId(const std::string& id);

// Every robot's Simulator, each seeing all the others (MovingRobot), in fleet order.
absl::StatusOr<std::vector<std::unique_ptr<Simulator>>> CreateFleet(const Scene& scene,
                                                                    const FleetSpec& fleet);

// Simulates the fleet into out_dir: robot_K/ (K = 0, 1, ...; each a run directory as WriteRun
// writes it, plus robots.json: where the others were at each of its scans) and fleet.json.
absl::Status WriteFleetRun(const Scene& scene, const FleetSpec& fleet,
                           const std::string& scene_path, const std::string& out_dir);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_FLEET_H_
