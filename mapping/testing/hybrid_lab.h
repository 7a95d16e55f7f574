// Test and benchmark support for the hybrid pass: a simulated lab map assembled from scans with
// their ground-truth poses (isolating the pass from registration), and scoring against the
// simulator's truth (objects.json, the scene's floor, ceilings and walls). PCL-free.
#ifndef HYBRIDMAP_MAPPING_TESTING_HYBRID_LAB_H_
#define HYBRIDMAP_MAPPING_TESTING_HYBRID_LAB_H_

#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/hybrid_map.h"
#include "core/point_cloud.h"
#include "mapping/hybrid/pass.h"
#include "sim/scene.h"

namespace hybridmap::mapping::testing {

struct SimulatedMap {
  sim::Scene scene;
  std::vector<sim::ObjectTruth> objects;  // objects.json
  core::PointCloud points;                // map frame, every scan at its true pose
  std::vector<core::PointCloud> scans;    // map frame, one per stop (for incremental passes)
  std::vector<core::Pose> sensor_poses;   // map ← sensor per stop
};

struct SimulatedMapOptions {
  std::string scene_path;
  // Stops per route: robot.path then the scene's extra routes (robot k follows route k), so the
  // survey covers the whole lab. {24} = 24 stops along the main route only.
  std::vector<int> stops_per_route = {9, 5, 5, 5};
  uint64_t seed = 1;
  // Only points (and truth objects) whose x, y lie in this box; empty box = all.
  Eigen::AlignedBox2d crop;
};
// LMS200 stop-and-scan run through the simulator library (no files), scans transformed by the
// ground-truth poses and concatenated.
absl::StatusOr<SimulatedMap> SimulateMap(const SimulatedMapOptions& options);

struct ObjectScore {
  int truth_library = 0;  // library instances in the truth (inside the crop)
  int detected = 0;
  int true_positives = 0;
  int distractors_labelled = 0;  // detections on a distractor
  double precision = 0, recall = 0;
  double max_position_error_m = 0, max_yaw_error_deg = 0;
  double median_position_error_m = 0, median_yaw_error_deg = 0;
  std::vector<std::string> lines;  // one per truth object / false positive, for logs
};
// A detection is a true positive when a truth instance of the same model lies within 0.5 m (one
// detection per instance, nearest first). Yaw errors are taken modulo the model's rotational
// symmetry (90° or 180° when the model's surface maps onto itself; none for a surface of
// revolution, whose yaw is not observable).
ObjectScore ScoreObjects(const std::vector<core::ObjectInstance>& detected,
                         const std::vector<sim::ObjectTruth>& truth,
                         const RecognitionLibrary& library);

struct StructureScore {
  bool floor_found = false;
  double floor_error_m = 0;
  int ceilings_expected = 0, ceilings_found = 0;  // true ceiling heights matched within 5 cm
  double max_ceiling_error_m = 0;                 // over the found ceilings
  int walls = 0;
  double max_wall_angle_deg = 0;  // each wall plane vs the nearest true wall face
  double max_wall_offset_m = 0;
  std::vector<std::string> lines;
};
StructureScore ScoreStructure(const std::vector<core::StructurePlane>& planes,
                              const sim::Scene& scene);

// The dirty region of a new scan: the x-y cells (cell_m) holding the scan's points within
// range_m (x-y) of `origin` whose leaf_m voxel `before` has no point in, one box per cell (z: the
// new points' extent). Empty when the scan adds nothing.
std::vector<Eigen::AlignedBox3f> NewVoxelCells(const core::PointCloud& before,
                                               const core::PointCloud& scan, double leaf_m,
                                               double cell_m, const Eigen::Vector3f& origin,
                                               double range_m);

// How far two hybrid maps of the same points are apart (an incremental pass vs a full pass).
// Planes are paired by kind, normal within 3° and offset within 5 cm; objects by model and
// position within 10 cm (nearest first). Yaw differences modulo the model's symmetry.
struct HybridDifference {
  int unmatched_planes = 0;  // in either map
  double max_plane_angle_deg = 0, max_plane_offset_m = 0;
  int unmatched_objects = 0;  // in either map
  double max_object_position_m = 0, max_object_yaw_deg = 0;
  std::vector<std::string> lines;
};
HybridDifference CompareHybridMaps(const core::HybridMap& a, const core::HybridMap& b,
                                   const RecognitionLibrary& library);

}  // namespace hybridmap::mapping::testing

#endif  // HYBRIDMAP_MAPPING_TESTING_HYBRID_LAB_H_
