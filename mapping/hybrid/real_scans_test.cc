// The hybrid pass's structure step on real scans (not level: their frames are tilted by 1–19°).
// Skipped unless HYBRIDMAP_REAL_DATA is set (to the data root, or to 1 for /work/shared/data/real)
// and the files exist (../shared/data/real/README.md says where they come from).
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <ostream>
#include <string>
#include <vector>

#include "io/scan_io.h"
#include "mapping/geometry/voxel.h"
#include "mapping/hybrid/internal.h"
#include "mapping/hybrid/pass.h"

namespace hybridmap::mapping {
namespace {

std::string RealDataRoot() {
  const char* env = std::getenv("HYBRIDMAP_REAL_DATA");
  if (env == nullptr || *env == '\0') return "";
  return std::string(env) == "1" ? "/work/shared/data/real" : env;
}

bool Horizontal(const core::StructurePlane& p) { return p.kind != core::PlaneKind::kWall; }

// Height of a horizontal plane above the map origin's x-y.
double HeightAtOrigin(const core::StructurePlane& p) {
  return -p.coefficients(3) / p.coefficients(2);
}

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) * 180.0 / M_PI;
}

// Extent of a wall's inliers along its horizontal direction.
void AlongExtent(const core::StructurePlane& wall, const Eigen::Vector3d& along, double* lo,
                 double* hi) {
  *lo = std::numeric_limits<double>::infinity();
  *hi = -*lo;
  for (const Eigen::Vector3f& q : wall.inliers) {
    const double a = along.dot(q.cast<double>());
    *lo = std::min(*lo, a);
    *hi = std::max(*hi, a);
  }
}

struct Scan {
  const char* path;  // under the data root
  // Where the floor is, measured independently of the pass (RANSAC then least squares, in a
  // script, on the points of the lowest large surface seen in side views of the scan levelled):
  // its height above the origin's x-y and the angle of its normal from the frame's z. The room
  // is 2.9 m high, tilted 1.0° and 1.7° in its two scans; A601 and B602 are offices 3.1 m high
  // seen by a nodding laser whose frame is tilted 13–15°, their floor mostly hidden by desks;
  // the lowest returns of their frame (z = 0.825–0.9 m near the sensor) are a slab level in the
  // scan's frame, not in the room's: no floor.
  double floor_height_m, floor_tilt_deg;
};

void PrintTo(const Scan& scan, std::ostream* os) { *os << scan.path; }

class HybridRealScansTest : public ::testing::TestWithParam<Scan> {};

// The structure of one real scan: one floor where the floor is, one ceiling plane per ceiling
// height, no two walls on one face (parallel within the merge angle, offsets within the merge
// distance, overlapping along the wall).
TEST_P(HybridRealScansTest, OneFloorOneCeilingPerHeightOneWallPerFace) {
  const std::string root = RealDataRoot();
  if (root.empty())
    GTEST_SKIP() << "set HYBRIDMAP_REAL_DATA (data root, or 1) to run on real scans";
  const std::string path = root + "/" + GetParam().path;
  if (access(path.c_str(), R_OK) != 0) GTEST_SKIP() << "real scan absent: " << path;
  const absl::StatusOr<core::PointCloud> scan = io::ReadScanFile(path);
  ASSERT_TRUE(scan.ok()) << scan.status();

  // The pass's structure step as BuildHybridMap runs it.
  const HybridOptions o;
  const internal::Points points = VoxelDownsample(*scan, o.leaf_m).points;
  const internal::Points normals = internal::EstimateNormals(points, o.normal_radius_m);
  std::vector<int> remainder;
  const std::vector<core::StructurePlane> planes = internal::ExtractPlanes(
      points, normals, o, &remainder, std::numeric_limits<double>::quiet_NaN());

  const Eigen::Vector3d up = internal::EstimateUp(normals, o);
  std::printf("  %s: %zu points, %zu at the leaf, up (%.3f %.3f %.3f), tilt %.2f°, %zu planes\n",
              GetParam().path, scan->points.size(), points.size(), up.x(), up.y(), up.z(),
              AngleDeg(up, Eigen::Vector3d::UnitZ()), planes.size());
  for (const core::StructurePlane& p : planes) {
    const Eigen::Vector3d n = p.coefficients.head<3>();
    if (Horizontal(p)) {
      std::printf(
          "    %-7s height %.3f m at the origin, n (%.3f %.3f %.3f), tilt %.2f°, %zu inliers\n",
          p.kind == core::PlaneKind::kFloor ? "floor" : "ceiling", HeightAtOrigin(p), n.x(), n.y(),
          n.z(), AngleDeg(n.z() < 0 ? -n : n, Eigen::Vector3d::UnitZ()), p.inliers.size());
    } else {
      const Eigen::Vector3d along = Eigen::Vector3d(-n.y(), n.x(), 0).normalized();
      double lo = 0, hi = 0;
      AlongExtent(p, along, &lo, &hi);
      std::printf("    wall    n (%.3f %.3f %.3f) d %.3f, along [%.2f, %.2f] m, %zu inliers\n",
                  n.x(), n.y(), n.z(), p.coefficients(3), lo, hi, p.inliers.size());
    }
  }

  int floors = 0;
  const core::StructurePlane* floor = nullptr;
  for (const core::StructurePlane& p : planes) {
    if (p.kind == core::PlaneKind::kFloor) {
      ++floors;
      floor = &p;
    }
  }
  ASSERT_EQ(floors, 1);
  EXPECT_NEAR(HeightAtOrigin(*floor), GetParam().floor_height_m, 0.10);
  EXPECT_NEAR(AngleDeg(floor->coefficients.head<3>(), Eigen::Vector3d::UnitZ()),
              GetParam().floor_tilt_deg, 1.0);

  const double cos_merge = std::cos(o.plane_merge_angle_rad);
  int ceilings = 0;
  for (size_t a = 0; a < planes.size(); ++a) {
    const core::StructurePlane& pa = planes[a];
    if (pa.kind == core::PlaneKind::kCeiling) {
      ++ceilings;
      // Parallel to the floor (a room's ceiling is), within what the pass allows each of them
      // (plane_angle_tolerance_rad from the map's up; the nodding laser's floor and ceiling are
      // ~1° apart).
      EXPECT_LE(AngleDeg(-pa.coefficients.head<3>(), floor->coefficients.head<3>()),
                2 * o.plane_angle_tolerance_rad * 180.0 / M_PI)
          << "ceiling " << a;
    }
    for (size_t b = a + 1; b < planes.size(); ++b) {
      const core::StructurePlane& pb = planes[b];
      if (pa.kind != pb.kind) continue;
      const Eigen::Vector3d na = pa.coefficients.head<3>(), nb = pb.coefficients.head<3>();
      // Walls: their horizontal directions (each may lean by up to the plane tolerance).
      const double cosine =
          Horizontal(pa) ? na.dot(nb) : na.head<2>().normalized().dot(nb.head<2>().normalized());
      if (cosine < cos_merge) continue;
      const double apart = std::abs(pa.coefficients(3) - pb.coefficients(3));
      if (Horizontal(pa)) {
        EXPECT_GT(apart, o.plane_merge_distance_m)
            << "two ceilings " << apart << " m apart: planes " << a << " and " << b;
        continue;
      }
      const Eigen::Vector3d along = Eigen::Vector3d(-na.y(), na.x(), 0).normalized();
      double lo_a = 0, hi_a = 0, lo_b = 0, hi_b = 0;
      AlongExtent(pa, along, &lo_a, &hi_a);
      AlongExtent(pb, along, &lo_b, &hi_b);
      const bool overlap = std::min(hi_a, hi_b) > std::max(lo_a, lo_b);
      EXPECT_FALSE(overlap && apart <= o.plane_merge_distance_m)
          << "two walls on one face, " << apart << " m apart: planes " << a << " and " << b;
    }
  }
  EXPECT_GE(ceilings, 1);
  int walls = 0;
  for (const core::StructurePlane& p : planes) walls += p.kind == core::PlaneKind::kWall;
  EXPECT_GE(walls, 2);
}

INSTANTIATE_TEST_SUITE_P(Scans, HybridRealScansTest,
                         ::testing::Values(Scan{"pcl_room_scans/room_scan1.pcd", -1.271, 1.00},
                                           Scan{"pcl_room_scans/room_scan2.pcd", -1.277, 1.70},
                                           Scan{"pcl_place_recognition/A601.pcd", 0.299, 13.16},
                                           Scan{"pcl_place_recognition/B602.pcd", 0.287, 13.50}),
                         [](const ::testing::TestParamInfo<Scan>& param) {
                           std::string name = param.param.path;
                           name = name.substr(name.rfind('/') + 1);
                           return name.substr(0, name.find('.'));
                         });

}  // namespace
}  // namespace hybridmap::mapping
