// Stray points far outside a scan, removed before the scan is quantised: Draco quantises
// positions over the cloud's bounding box, so three returns 10 km away turn a 25 k-point frame
// 5 m across into 0.6 m steps (core/draco_codec.h, DracoQuantizationBound).
//
// Thread safety: reentrant; nothing is shared between calls.
#ifndef HYBRIDMAP_CORE_SCAN_OUTLIERS_H_
#define HYBRIDMAP_CORE_SCAN_OUTLIERS_H_

#include <cstddef>

#include "core/point_cloud.h"

namespace hybridmap::core {

// Which points are strays: those outside the cloud's robust box — per axis, the coordinates
// between the kOutlierQuantile and 1 - kOutlierQuantile quantiles — widened on every side by
// kOutlierMarginExtents times the box's largest extent (at least kOutlierMinMarginM). Only a few:
// when more than kOutlierMaxFraction of the points are outside, the cloud is spread, not stray,
// and nothing is removed.
inline constexpr double kOutlierQuantile = 0.001;
inline constexpr double kOutlierMarginExtents = 1.0;
inline constexpr double kOutlierMinMarginM = 1.0;
inline constexpr double kOutlierMaxFraction = 0.01;

struct OutlierRemoval {
  size_t removed = 0;       // points removed
  Bounds kept_box;          // the box points had to be in (meaningful only when removed > 0)
  double farthest_m = 0.0;  // the largest distance of a removed point from that box
};

// Removes the strays of `cloud` (points and their intensities), keeping the order of the rest.
// Expects finite points. Clouds of fewer than 1 / kOutlierQuantile points are left alone (their
// quantiles are their extremes).
OutlierRemoval RemoveFarOutliers(PointCloud* cloud);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_SCAN_OUTLIERS_H_
