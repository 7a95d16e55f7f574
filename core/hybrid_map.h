// The hybrid map in memory: structure as planes with points, recognised furniture as library
// models with a pose, the rest as triangle meshes (first paper, section "hybrid map").
//
// Value types only: no PCL, no protobuf, no SQLite. The hybrid pass (mapping/hybrid) produces a
// HybridMap; the tile codec stores its parts in the layers `structure`, `objects`, `meshes` and
// `clusters`; the exporters (export/) write it as VRML, glTF, PLY, PCD and an XML manifest.
// All coordinates are in the map frame, metres.
#ifndef HYBRIDMAP_CORE_HYBRID_MAP_H_
#define HYBRIDMAP_CORE_HYBRID_MAP_H_

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "core/pose.h"

namespace hybridmap::core {

// What a structure plane is. Values may be stored: never renumber.
enum class PlaneKind : uint8_t {
  kFloor = 0,
  kCeiling = 1,
  kWall = 2,
};

// One plane of the static structure. `id` is stable across versions: a later pass that finds the
// same plane (same kind, normal within a few degrees, offset within a few cm) keeps its id.
struct StructurePlane {
  uint64_t id = 0;
  PlaneKind kind = PlaneKind::kWall;
  // n·p + d = 0 with |n| = 1; for the floor n points up (+z), for the ceiling down, for a wall
  // towards the side the sensor saw it from.
  Eigen::Vector4d coefficients = Eigen::Vector4d::Zero();
  std::vector<Eigen::Vector3f> inliers;  // downsampled inlier points
  std::vector<Eigen::Vector3f> outline;  // closed polygon in the plane, counter-clockwise seen
                                         // against the normal; first point not repeated
};

// A Euclidean cluster of what is left after the structure is removed.
struct Cluster {
  uint64_t id = 0;
  std::vector<Eigen::Vector3f> points;
};

// A recognised library object. The fields are those of the simulator's objects.json (`id`,
// `model_id`, `class`, `pose`, `size`) plus what recognition knows.
struct ObjectInstance {
  std::string id;        // stable instance id, e.g. "obj-000012"
  std::string model_id;  // library model, e.g. "chair_plastic"
  std::string class_name;
  Pose pose;                                           // map ← model
  Eigen::Vector3d size = Eigen::Vector3d::Zero();      // model bounding box extent, metres
  double confidence = 0.0;                             // 0..1
  Eigen::Vector3d bbox_min = Eigen::Vector3d::Zero();  // axis-aligned, map frame
  Eigen::Vector3d bbox_max = Eigen::Vector3d::Zero();
  uint64_t cluster_id = 0;  // the cluster it was recognised from
  double fitness_rmse_m = 0.0;
};

// A triangle mesh of an unrecognised cluster.
struct TriangleMesh {
  uint64_t id = 0;
  uint64_t cluster_id = 0;
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> triangles;  // indices into `vertices`, counter-clockwise outside
};

struct HybridMap {
  std::vector<StructurePlane> planes;
  std::vector<ObjectInstance> objects;
  std::vector<TriangleMesh> meshes;
  std::vector<Cluster> clusters;  // every cluster, recognised or not
};

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_HYBRID_MAP_H_
