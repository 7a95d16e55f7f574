// The naive PCL sequence the hybrid benchmark compares against, on the same map: VoxelGrid,
// unconstrained RANSAC planes on the whole cloud (the largest ones, until few points are left),
// Euclidean clustering, VFH of each cluster vs the library's signatures (nearest neighbour), and
// greedy projection triangulation of every cluster with PCL's tutorial parameters.
#ifndef HYBRIDMAP_MAPPING_BASELINES_HYBRID_BASELINE_H_
#define HYBRIDMAP_MAPPING_BASELINES_HYBRID_BASELINE_H_

#include "core/point_cloud.h"
#include "mapping/hybrid/pass.h"

namespace hybridmap::mapping {

struct NaiveHybridResult {
  int planes = 0, clusters = 0, labelled = 0, triangles = 0;
  double total_s = 0;
};
NaiveHybridResult RunNaiveHybridBaseline(const core::PointCloud& map_points,
                                         const RecognitionLibrary& library, double leaf_m);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_BASELINES_HYBRID_BASELINE_H_
