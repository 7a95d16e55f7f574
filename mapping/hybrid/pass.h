// The hybrid pass (first paper, "hybrid map"): a registered point map becomes structure planes
// (floor, ceilings, walls), Euclidean clusters of the rest, recognised library objects with a
// 6-DoF pose, and triangle meshes of the clusters nothing in the library explains.
//
//   map points ─► voxel grid (leaf_m) ─► orientation-constrained RANSAC planes in the map's
//   level frame (up from the normals; each plane's own normal by least squares within the
//   tolerance; one plane per surface; floor the lowest large horizontal plane, a ceiling per
//   region at the top, vertical walls; inliers trimmed) ─► Euclidean
//   clusters of the remainder (kd-tree) ─► VFH of each cluster vs the library's view signatures
//   (k nearest, distance threshold) ─► yaw search + ICP of each candidate model ─► accepted when
//   the aligned model explains the cluster (fitness) ─► objects; the rest ─► meshes.
//
// PCL-free header: PCL stays inside the .cc files of mapping/ (see CMakeLists.txt).
// Errors: INVALID_ARGUMENT for bad options or input (non-finite points, empty region),
// NOT_FOUND / INVALID_ARGUMENT (naming the file) for a missing or malformed library file.
// Thread-safety: every function here is reentrant; a RecognitionLibrary is immutable after Load /
// AddModel* returns and may be shared by concurrent passes (const methods only).
#ifndef HYBRIDMAP_MAPPING_HYBRID_PASS_H_
#define HYBRIDMAP_MAPPING_HYBRID_PASS_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <unordered_set>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/hybrid_map.h"
#include "core/point_cloud.h"

namespace hybridmap::mapping {

// pcl::VFHSignature308: 45 + 45 + 45 (angles) + 45 (distance) + 128 (viewpoint) bins.
inline constexpr int kVfhBins = 308;
using VfhSignature = std::array<float, kVfhBins>;

// The paper's minimum cluster size (800 points) was taken at this point spacing.
inline constexpr int kPaperMinClusterPoints = 800;
inline constexpr double kPaperLeafM = 0.01;

struct HybridOptions {
  // Input: the map is voxel-downsampled to this leaf (centroid voxel grid) before the pass.
  double leaf_m = 0.04;

  // Structure. RANSAC distance threshold, and how far a plane's normal may be from vertical
  // (floor/ceiling) or from horizontal (walls).
  double plane_distance_m = 0.03;
  double plane_angle_tolerance_rad = 0.035;  // 2°
  int ransac_max_iterations = 500;
  // The level frame: real map frames are not level (registered maps without gravity 0.6–2.7°,
  // the nodding-laser scans of pcl_place_recognition 13–15°), so the planes are fitted in the frame
  // whose up is the map's: the dominant direction of the normals within this of z (floors and
  // ceilings; EstimateUp). 20° covers the tilts seen on real data and stays far from walls
  // (90°). 0 takes z as up.
  double max_map_tilt_rad = 0.35;
  // One surface, one plane: planes of one kind whose normals (walls: their horizontal
  // directions) are within plane_merge_angle_rad and whose offsets differ by at most
  // plane_merge_distance_m (walls: overlapping along the wall too) are merged. 6 cm = 2 ×
  // plane_distance_m: the two planes' inlier bands touch, and a surface seen with the sensor's
  // range noise (LMS200: σ ≈ 1 cm, ±3 cm at 3σ) plus a few cm of registration error cannot be told
  // from two surfaces that close. A real ceiling tilted against a level plane came out as 3–7
  // "ceilings" 2–7 cm apart without it.
  double plane_merge_distance_m = 0.06;
  double plane_merge_angle_rad = 0.035;  // 2°, as plane_angle_tolerance_rad
  // Horizontal planes: the floor is the lowest horizontal plane of at least min_floor_area_m2
  // (inliers × leaf_m²) with at most max_points_below_floor_fraction of the map's points more
  // than floor_band_m below it (a table top has its legs, chairs and the walls' lower parts
  // below it, a few to tens of percent of the map; a floor only noise, reflections and the odd
  // return of the robot itself: almost none in the real scans). 1 m²: a cluttered office
  // shows ~2 m² of its floor between desks (A601); smaller low patches are steps and pits. Ceilings
  // are horizontal planes whose height is within ceiling_band_m of the highest points of their
  // region (the map is split into ceiling_region_m square columns so rooms with different ceiling
  // heights each get theirs).
  double min_floor_area_m2 = 1.0;
  double max_points_below_floor_fraction = 0.01;
  double floor_band_m = 0.25;
  double ceiling_band_m = 0.25;
  double ceiling_region_m = 1.0;
  // No ceiling lower than this above the bottom of the map (table tops are never ceilings).
  double min_ceiling_height_m = 1.8;
  // Walls: vertical planes whose largest connected piece (in the plane, cells of
  // wall_connect_cell_m) has at least this many inliers and this much length and height.
  int min_wall_inliers = 400;
  double min_wall_height_m = 1.0;
  double min_wall_length_m = 1.0;
  int max_walls = 64;
  double wall_connect_cell_m = 0.15;
  // A wall reaches up to at least the lowest ceiling minus this (tall furniture faces do not).
  double wall_top_below_ceiling_m = 0.4;
  // Plane inliers are kept at this spacing (StructurePlane::inliers), projected onto the plane;
  // 0 keeps them at leaf_m. The plane (coefficients, outline) is the structure; its points are a
  // sparse picture of it, so 15 cm (the paper downsamples the structure too; docs/hybrid.md).
  double plane_inlier_leaf_m = 0.15;
  // Outline: 0 = convex hull in the plane (the only one implemented; other values are refused).
  double outline_alpha_m = 0.0;

  // Clusters: Euclidean clustering on a kd-tree of the remainder.
  double cluster_tolerance_m = 0.10;
  // Minimum cluster size; <= 0 = the paper's 800 points scaled by the area a point covers,
  // 800 · (kPaperLeafM / leaf_m)², never below 30 (see EffectiveMinClusterPoints).
  int min_cluster_points = 0;
  int max_cluster_points = 400000;

  // Recognition. VFH candidates: the k nearest library view signatures (chi-square-like L1
  // distance on normalised histograms) below vfh_max_distance; each candidate model is aligned
  // by a yaw search (yaw_steps over 2π) and ICP; accepted when at least min_explained_fraction of
  // the cluster lies within fitness_distance_m of the aligned model and the RMSE of those points
  // is at most max_fitness_rmse_m.
  double normal_radius_m = 0.08;
  int vfh_neighbours = 12;
  double vfh_max_distance = 1.2;
  int yaw_steps = 36;
  int icp_max_iterations = 16;
  double fitness_distance_m = 0.05;
  double max_fitness_rmse_m = 0.03;
  double min_explained_fraction = 0.85;
  // ... and the truncated quadratic fitness of the points in its box, mean of 1 − d²/T² with
  // T = fitness_distance_m (0 for points farther), at least this: it also ranks hypotheses.
  double min_fitness_score = 0.75;
  // The aligned model must also not predict surface where the map is empty: the covered samples
  // (map points within fitness_distance_m) over those plus the returns the uncovered samples a
  // viewpoint could see (self-occlusion z-buffer, no wall or map content in between) should
  // have had (see sensor_angular_step_rad) must be at least this (docs/hybrid.md, Recognition).
  double min_model_coverage = 0.6;
  // Sensor origins (map frame) of the scans that made the map, e.g. the registered trajectory
  // composed with the extrinsic. Empty: every exterior model sample counts for the coverage.
  std::vector<Eigen::Vector3f> viewpoints;
  // Viewpoints farther than this from a hypothesis are not used for its coverage.
  double viewpoint_range_m = 12.0;
  // Angular spacing of the sensor's beams (geometric mean of the two directions; the LMS200 on
  // its rotating unit: 0.5° in the fan × 1° between fans → 0.71°). A model sample a viewpoint
  // sees (no wall of the pass's structure in between, not self-occluded) is expected to have a
  // return within fitness_distance_m with the chance π·fitness² / beam footprint on its surface
  // ((distance·step)² / cos incidence), at most 1.
  double sensor_angular_step_rad = 0.012341;
  // Recognition runs on this many threads (clusters in parallel; results do not depend on it).
  int threads = 2;
  // Clusters whose x-y extent (box diagonal) exceeds this are not furniture (strips of wall
  // left by doorways and corners): they go straight to meshes.
  double max_recognition_extent_m = 6.0;
  // Candidate models taller than the cluster, or wider than its diagonal, by more than this
  // are skipped (the floor trims the bottom of a cluster).
  double max_size_mismatch_m = 0.15;

  // Meshes of unrecognised clusters (greedy projection triangulation).
  double mesh_search_radius_m = 0.12;
  double mesh_mu = 2.5;
  int mesh_max_neighbours = 60;
};

// OK, or INVALID_ARGUMENT naming the first bad field and its allowed range.
absl::Status ValidateHybridOptions(const HybridOptions& options);
// min_cluster_points, or the paper's figure scaled by leaf size when it is <= 0.
int EffectiveMinClusterPoints(const HybridOptions& options);

// One library model as recognition sees it.
struct RecognitionModel {
  std::string id;                                        // "chair_plastic"
  std::string class_name;                                // "chair"
  Eigen::Vector3f size_m = Eigen::Vector3f::Zero();      // width (x), depth (y), height (z)
  Eigen::Vector3f bounds_min = Eigen::Vector3f::Zero();  // mesh bounds, model frame
  Eigen::Vector3f bounds_max = Eigen::Vector3f::Zero();
  std::string mesh_path;  // the PLY it came from ("" if in memory)
  // Model frame as the library's: origin at the bottom centre, z up, front -y.
  std::vector<Eigen::Vector3f> surface_points;  // evenly sampled surface (alignment, fitness)
  std::vector<VfhSignature> signatures;         // one per simulated viewpoint (+ all around)
};

// How view signatures are generated (at library build time and for uploaded models). Changing
// any value changes the committed signature files: bump kSignatureFormatVersion then.
struct SignatureOptions {
  int azimuth_steps = 12;  // viewpoints around the model
  std::vector<double> elevations_rad = {0.15, 0.45};
  double view_distance_m = 3.0;     // viewpoint distance from the model centre
  double sample_spacing_m = 0.015;  // surface sampling before the visibility test
  double leaf_m = 0.04;             // must match HybridOptions::leaf_m of the pass
  double normal_radius_m = 0.08;    // must match HybridOptions::normal_radius_m
};
inline constexpr int kSignatureFormatVersion = 1;

// A mesh in the model frame (see RecognitionModel).
struct ModelMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> triangles;
};

// VFH signatures of `mesh` seen from the viewpoints of `options` (visible surface only), plus
// one of the whole model. Deterministic: same mesh and options → same bytes.
absl::StatusOr<std::vector<VfhSignature>> ComputeViewSignatures(const ModelMesh& mesh,
                                                                const SignatureOptions& options);
// `<dir>/<id>.vfh`: a text file ("hybridmap.vfh <version> <count> 308" then one signature per
// line, %.6g), written deterministically.
absl::Status WriteSignatureFile(const std::string& path,
                                const std::vector<VfhSignature>& signatures);
absl::StatusOr<std::vector<VfhSignature>> ReadSignatureFile(const std::string& path);

class RecognitionLibrary {
 public:
  RecognitionLibrary() = default;

  // Reads `<models_dir>/library.json` and, for each model with in_library true, `<id>.ply` and
  // `<id>.vfh` (signatures computed with SignatureOptions defaults when the file is missing).
  // Distractors are not loaded.
  static absl::StatusOr<RecognitionLibrary> Load(const std::string& models_dir);

  // Adds one model at run time (operators upload models): mesh read from a binary or ASCII PLY
  // in the model frame, signatures computed here. INVALID_ARGUMENT for an empty id, a duplicate
  // id, or a mesh without triangles; the library is unchanged on error. Not thread-safe with
  // concurrent readers: build the library, then share it.
  absl::Status AddModelFromMeshFile(const std::string& id, const std::string& class_name,
                                    const std::string& mesh_path);
  absl::Status AddModel(const std::string& id, const std::string& class_name, const ModelMesh& mesh,
                        const std::string& mesh_path = "");

  const std::vector<RecognitionModel>& models() const { return models_; }
  const RecognitionModel* Find(const std::string& id) const;
  bool empty() const { return models_.empty(); }

 private:
  absl::Status AddModelWithSignatures(RecognitionModel model, const ModelMesh& mesh);
  std::vector<RecognitionModel> models_;
};

// What a pass did, for logs and benchmarks.
struct HybridStats {
  size_t input_points = 0;
  size_t downsampled_points = 0;
  size_t structure_points = 0;  // inliers of all planes (at leaf_m)
  size_t remainder_points = 0;
  int planes = 0;
  int clusters = 0;
  int objects = 0;
  int meshes = 0;
  // Clusters that went through recognition and meshing, and (incremental passes) clusters equal
  // to a previous one that kept its objects and meshes without recognition.
  int recognised_clusters = 0;
  int reused_clusters = 0;
  // Seconds (wall clock); recognition_s and mesh_s are summed over the clusters (CPU time of
  // the workers). structure_s includes normals_s.
  double normals_s = 0;
  double downsample_s = 0, structure_s = 0, cluster_s = 0, recognition_s = 0, mesh_s = 0,
         total_s = 0;
};

// The full pass over `map_points` (map frame). An empty library recognises nothing (every
// cluster becomes a mesh). When `previous` is given, planes that match one of its planes (same
// kind, normal within 3°, offset within 5 cm) keep its id, and so do objects of the same model
// within 10 cm; new ids continue after the largest previous one.
absl::StatusOr<core::HybridMap> BuildHybridMap(const core::PointCloud& map_points,
                                               const RecognitionLibrary& library,
                                               const HybridOptions& options,
                                               HybridStats* stats = nullptr,
                                               const core::HybridMap* previous = nullptr);

// Where an incremental pass works, in x-y columns (z unbounded) of cell_m square cells:
//   dirty = the dirty boxes grown by cluster_tolerance_m: only points here may start new planes
//          (elsewhere the previous pass already decided what is structure);
//   work = dirty and the previous clusters whose x-y box it touches, grown likewise: points here
//          are re-assigned to planes and re-clustered;
//   read = work grown by the normal radius and one leaf: the map points the pass needs (normals
//          of the work points see their whole neighbourhood).
// Everything outside `work` is carried over from the previous pass unchanged (ids too).
struct HybridUpdateRegion {
  double cell_m = 0.25;
  std::unordered_set<int64_t> dirty, work, read;  // packed cell keys (CellKey); dirty ⊆ work
  std::vector<uint64_t> recomputed_clusters;      // ids of the previous clusters re-clustered
  Eigen::AlignedBox2f read_bounds;                // x-y bounds of `read`

  int64_t CellKey(float x, float y) const;
  bool Dirty(const Eigen::Vector3f& p) const { return dirty.count(CellKey(p.x(), p.y())) > 0; }
  bool Works(const Eigen::Vector3f& p) const { return work.count(CellKey(p.x(), p.y())) > 0; }
  bool Reads(const Eigen::Vector3f& p) const { return read.count(CellKey(p.x(), p.y())) > 0; }
  // True when the x-y square [lo, hi] (e.g. a tile) holds a read cell.
  bool ReadsAny(const Eigen::Vector2f& lo, const Eigen::Vector2f& hi) const;
};
// INVALID_ARGUMENT for no box, an empty or non-finite box, or bad options.
absl::StatusOr<HybridUpdateRegion> PlanHybridUpdate(const std::vector<Eigen::AlignedBox3f>& dirty,
                                                    const core::HybridMap& previous,
                                                    const HybridOptions& options);

// Incremental pass after new scans changed the `dirty` boxes (axis-aligned, map frame; e.g. the
// cells that gained points). `map_points` needs to hold only the points PlanHybridUpdate's `read`
// region covers (more are ignored). Planes of `previous` are kept (ids and coefficients; their
// inliers in the work region refreshed with the points they explain) and new planes are searched
// in the work region's points no plane explains; the previous clusters the dirty boxes touch are
// re-clustered with the rest of the work region, and only clusters that are new or changed go
// through recognition and meshing (an unchanged one keeps its id, objects and meshes); clusters,
// objects and meshes outside are carried over. The result matches a full pass over the same map
// within the bounds the tests state (docs/hybrid.md). INVALID_ARGUMENT for an empty region.
absl::StatusOr<core::HybridMap> UpdateHybridMap(const core::PointCloud& map_points,
                                                const std::vector<Eigen::AlignedBox3f>& dirty,
                                                const core::HybridMap& previous,
                                                const RecognitionLibrary& library,
                                                const HybridOptions& options,
                                                HybridStats* stats = nullptr);
// One dirty box.
absl::StatusOr<core::HybridMap> UpdateHybridMap(const core::PointCloud& map_points,
                                                const Eigen::AlignedBox3f& dirty,
                                                const core::HybridMap& previous,
                                                const RecognitionLibrary& library,
                                                const HybridOptions& options,
                                                HybridStats* stats = nullptr);

// The paper's size report is core::ComputeHybridSizeReport (core/hybrid_size.h).

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_HYBRID_PASS_H_
