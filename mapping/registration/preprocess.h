// Scan preprocessing: sanitise (NaN/Inf, range), centroid voxel grid, outlier removal. Sensor
// frame in, sensor frame out. Stateless and thread-compatible. No PCL in this header.
#ifndef HYBRIDMAP_MAPPING_REGISTRATION_PREPROCESS_H_
#define HYBRIDMAP_MAPPING_REGISTRATION_PREPROCESS_H_

#include <cstddef>

#include "core/point_cloud.h"
#include "mapping/registration/options.h"

namespace hybridmap::mapping {

struct PreprocessStats {
  size_t input = 0;
  size_t non_finite = 0;     // dropped: a NaN/Inf coordinate
  size_t out_of_range = 0;   // dropped: |p| < min_range_m or > max_range_m
  size_t low_intensity = 0;  // dropped: intensity < min_intensity
  size_t after_voxel = 0;
  size_t outliers = 0;  // dropped by the outlier filter
  size_t output = 0;
};

// Drops points with a non-finite coordinate, a range outside [min_range_m, max_range_m] or an
// intensity below min_intensity.
core::PointCloud Sanitise(const core::PointCloud& scan, const PreprocessOptions& options,
                          PreprocessStats* stats = nullptr);

// The points statistical outlier removal keeps: mean distance to the `mean_k` nearest neighbours
// ≤ μ + stddev_multiplier·σ over the cloud (pcl::StatisticalOutlierRemoval).
core::PointCloud RemoveStatisticalOutliers(const core::PointCloud& cloud, int mean_k,
                                           double stddev_multiplier);

// The points with at least `min_neighbours` other points in the 3×3×3 cells around their own
// cell. Cells have edge `cell_m`, or cell_per_m × the range for points farther from the origin
// (the sensor: clouds in the sensor frame) than cell_m / cell_per_m, in shells of ranges growing
// by 1.5× — a sensor's angular steps sample far surfaces sparsely. cell_per_m = 0: fixed cells.
core::PointCloud RemoveIsolatedPoints(const core::PointCloud& cloud, double cell_m,
                                      int min_neighbours, double cell_per_m = 0.0);

// Sanitise → VoxelDownsample(voxel_leaf_m) → outlier filter. Removing outliers after the voxel
// grid costs a fraction of SOR on the full scan (the kNN runs on far fewer points) and removes
// the same isolated returns: a stray point stays a lone voxel, far from any surface.
core::PointCloud Preprocess(const core::PointCloud& scan, const PreprocessOptions& options,
                            PreprocessStats* stats = nullptr);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_REGISTRATION_PREPROCESS_H_
