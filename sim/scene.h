// A simulated environment: the data file (JSON, format in docs/simulator.md), its validation,
// and its geometry (walls with doorways, floor, ceilings, placed models, people) in the map frame.
#ifndef HYBRIDMAP_SIM_SCENE_H_
#define HYBRIDMAP_SIM_SCENE_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/mesh.h"
#include "sim/model_library.h"

namespace hybridmap::sim {

inline constexpr char kSceneFormat[] = "hybridmap.scene";
inline constexpr int kSceneFormatVersion = 1;

struct WallOpening {
  double at_m = 0.0;  // distance of the opening's start from the wall's `from` end
  double width_m = 0.9;
  double height_m = 2.1;  // doorway height; the wall continues above it
};

// A straight wall between two points of its centre line (map frame, metres).
struct Wall {
  Eigen::Vector2d from = Eigen::Vector2d::Zero();
  Eigen::Vector2d to = Eigen::Vector2d::Zero();
  double thickness_m = 0.2;
  double height_m = 3.0;
  std::vector<WallOpening> openings;
};

// A horizontal ceiling panel over an axis-aligned rectangle.
struct CeilingRegion {
  std::string name;
  Eigen::Vector2d min = Eigen::Vector2d::Zero();
  Eigen::Vector2d max = Eigen::Vector2d::Zero();
  double height_m = 3.0;
};

// One instance of a library or distractor model: the model frame's pose in the map.
struct PlacedObject {
  std::string id;
  std::string model_id;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  double yaw_rad = 0.0;
};

// A person walking back and forth along `path` (an upright 8-sided prism).
struct Person {
  std::string id;
  std::vector<Eigen::Vector2d> path;
  double speed_m_s = 0.8;
  double radius_m = 0.25;
  double height_m = 1.75;
};

struct Scene {
  std::string name;
  std::string models_dir;  // absolute, or relative to the working directory after loading
  Eigen::Vector2d floor_min = Eigen::Vector2d::Zero();
  Eigen::Vector2d floor_max = Eigen::Vector2d::Zero();
  std::vector<CeilingRegion> ceilings;
  std::vector<Wall> walls;
  std::vector<PlacedObject> objects;
  std::vector<Person> people;
  std::vector<Eigen::Vector2d> robot_path;  // the route the robot drives, map frame
  // Additional routes for multi-robot runs (robot k > 0 uses robot_paths[k-1], wrapping).
  std::vector<std::vector<Eigen::Vector2d>> extra_robot_paths;
};

// Parses and validates a scene file. `models_dir` in the file is resolved relative to the file.
// INVALID_ARGUMENT names the file and the offending key (unknown keys are errors).
absl::StatusOr<Scene> LoadScene(const std::string& path);
absl::StatusOr<Scene> ParseScene(const std::string& json_text, const std::string& base_dir,
                                 const std::string& what = "scene");

// The reflectivity (0..1) the sensor models use for each kind of surface.
struct SurfaceReflectivity {
  float structure = 0.6f;
  float furniture = 0.7f;
  float person = 0.5f;
  float robot = 0.4f;  // another robot of a fleet
};

// One rigid piece of the scene's geometry, in the map frame.
struct Surface {
  enum class Kind { kStructure, kObject, kPerson };
  Kind kind = Kind::kStructure;
  std::string id;  // "structure", the object's id, the person's id
  float reflectivity = 0.6f;
  TriangleMesh mesh;
};

// Ground truth of one placed instance (what objects.json holds).
struct ObjectTruth {
  std::string id;
  std::string model_id;
  std::string class_name;
  bool in_library = true;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3f size_m = Eigen::Vector3f::Zero();
};

// The static geometry: surface 0 is the structure (floor, ceilings, walls), then one surface
// per placed object in file order. Models are loaded from scene.models_dir.
struct SceneGeometry {
  std::vector<Surface> surfaces;
  std::vector<ObjectTruth> objects;
};
absl::StatusOr<SceneGeometry> BuildSceneGeometry(const Scene& scene,
                                                 const SurfaceReflectivity& reflectivity = {});

// The structure alone (floor, ceilings, walls with their doorways).
TriangleMesh BuildStructureMesh(const Scene& scene);

// Where a person is at time t (seconds from the start): ping-pong along the path.
Eigen::Vector2d PersonPosition(const Person& person, double t_s);
TriangleMesh PersonMesh(const Person& person, const Eigen::Vector2d& position);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_SCENE_H_
