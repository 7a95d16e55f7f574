// Internals of the hybrid pass shared between its translation units (one TU per heavy PCL
// module: structure, recognition, library, mesh). PCL-free; not for use outside mapping/hybrid.
#ifndef HYBRIDMAP_MAPPING_HYBRID_INTERNAL_H_
#define HYBRIDMAP_MAPPING_HYBRID_INTERNAL_H_

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "core/hybrid_map.h"
#include "mapping/hybrid/pass.h"

namespace hybridmap::mapping::internal {

using Points = std::vector<Eigen::Vector3f>;

// The centroids of the occupied voxels of edge `leaf_m` (VoxelDownsample on bare points).
Points Downsample(const Points& points, double leaf_m);

// Unit normals (k nearest within `radius_m`, flipped towards +z for horizontal ones and, for the
// rest, towards `view_hint`'s side when finite: not needed by the pass). Points without enough
// neighbours get a NaN normal.
Points EstimateNormals(const Points& points, double radius_m);

// The map's up (unit, map frame): the dominant direction of the normals within
// max_map_tilt_rad of z (floors and ceilings), to plane_angle_tolerance_rad; z when
// max_map_tilt_rad is 0 or fewer than min_wall_inliers normals are that close to z.
Eigen::Vector3d EstimateUp(const Points& normals, const HybridOptions& options);

// Orientation-constrained RANSAC structure extraction in the level frame (the map rotated about
// its origin so that `known_up`, or EstimateUp(normals) when it is not finite, is z): horizontal
// and vertical there within plane_angle_tolerance_rad, each surface one plane. Returns the planes
// in the map frame (unit normals; ids 0, inliers at the pass leaf, outline empty) and sets
// `remainder` to the indices of the points no plane took. `known_lowest_ceiling` (NaN when none):
// the lowest ceiling's height along up (its offset, coefficients(3), the normal facing down)
// already known (incremental passes), for the walls' height test when the region's own ceiling
// points are taken. `floor_known`: the map already has its floor (incremental passes: its points
// in the region were explained by it before), so no floor is searched; the lowest large
// horizontal plane of a region's remaining points is a table top.
std::vector<core::StructurePlane> ExtractPlanes(
    const Points& points, const Points& normals, const HybridOptions& options,
    std::vector<int>* remainder, double known_lowest_ceiling,
    const Eigen::Vector3d& known_up =
        Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN()),
    bool floor_known = false);

// Euclidean clusters (indices into `points`) of at least min_points and at most max_points,
// largest first.
std::vector<std::vector<int>> EuclideanClusters(const Points& points, double tolerance_m,
                                                int min_points, int max_points);

// VFH signature (normalised to sum 1) of a cloud with its normals; viewpoint at `viewpoint`.
VfhSignature ComputeVfh(const Points& points, const Points& normals,
                        const Eigen::Vector3f& viewpoint);

// What recognition considered for one cluster (diagnostics: bench/hybrid_recognition_diag).
struct RecognitionTrace {
  struct Candidate {
    std::string model_id;
    double vfh_distance = 0;
    bool fits = false;      // size gate
    bool searched = false;  // among the candidates aligned
  };
  struct Hypothesis {
    std::string model_id;
    double x = 0, y = 0, yaw = 0;  // refined pose
    double coverage = 0, rmse = 0, fitness = 0;
    double wall_penetration = 0;               // how far the model reaches into a wall (m)
    int explained = 0, in_box = 0, spill = 0;  // spill: unexplained points near the box
    bool kept = false;                         // passed the coverage gate
    bool accepted = false;                     // in the final selection
  };
  std::vector<Candidate> candidates;  // every library model, nearest VFH first
  std::vector<Hypothesis> hypotheses;
  std::string note;  // why recognition stopped early, if it did
};

// Recognises library objects in clusters. Built once per pass (per-model search structures);
// Recognise is const and may run concurrently.
class Recogniser {
 public:
  // `structure`: the pass's planes, whose walls hide the hypotheses behind them from a
  // viewpoint; `map_points`: every point of the map (occluders of the coverage test).
  Recogniser(const RecognitionLibrary& library, const HybridOptions& options,
             const std::vector<core::StructurePlane>& structure = {},
             const Points& map_points = {});
  ~Recogniser();
  Recogniser(const Recogniser&) = delete;
  Recogniser& operator=(const Recogniser&) = delete;

  // `cluster` at the pass leaf with its normals; objects stand on the floor at `floor_z`
  // (upright: the pose is x, y, yaw). Appends accepted objects (id empty, cluster_id set) and
  // returns the indices of the cluster points none of them explains.
  std::vector<int> Recognise(const Points& cluster, const Points& normals, uint64_t cluster_id,
                             double floor_z, std::vector<core::ObjectInstance>* objects,
                             RecognitionTrace* trace = nullptr) const;

 private:
  struct Impl;
  Impl* impl_;
};

// Greedy projection triangulation of one cluster.
core::TriangleMesh TriangulateCluster(const Points& points, const HybridOptions& options);

// Silences PCL's console for the pass's expected outcomes, once per process: greedy
// triangulation warns for every fringe vertex it marks as a boundary ("Not enough neighbors are
// considered"), and RANSAC reports an error for every pool holding no plane ("RANSAC found no
// model", "Error segmenting the model"): dozens of lines per hybrid pass in the daemon's log, all
// of them answers the pass handles. Our own errors are statuses, never PCL's console.
void QuietPclConsole();
// Convex hull of plane inliers projected into the plane, counter-clockwise against the normal.
Points PlaneOutline(const Points& inliers, const Eigen::Vector4d& coefficients);

// Evenly spaced surface samples of a mesh (deterministic), and the subset visible from
// viewpoints around the model (z-buffer), for alignment and view signatures.
Points SampleSurface(const ModelMesh& mesh, double spacing_m);
Points VisibleFrom(const Points& samples, const Eigen::Vector3f& viewpoint, double pixel_rad);
std::vector<int> VisibleIndices(const Points& samples, const Eigen::Vector3f& viewpoint,
                                double pixel_rad);

}  // namespace hybridmap::mapping::internal

#endif  // HYBRIDMAP_MAPPING_HYBRID_INTERNAL_H_
