// Why recognition misses an object (not part of ctest): the full hybrid pass on the simulated lab
// map (ground-truth poses, so registration plays no part), then for every true object the
// clusters holding its points (segmentation), the rank of its model among the VFH neighbours,
// the best hypothesis of its model (pose error, coverage, precision, RMSE) and what won.
//
//   hybrid_recognition_diag [--east] [--all] [--points FILE]
// --east: the east lab of HybridLabTest (route 2, 8 stops, x >= 18.2 m); default the full
// survey of hybrid_bench. --all: every object, not only the misses and wrong poses.
// --points FILE: the pass on these map points instead (a PCD/PLY, e.g. `hybridmap map export
// lab points.pcd` of the survey a hybridmapd registered: bench/fleet_survey.sh --objects),
// scored against the same truth; the viewpoints stay the survey's true sensor poses.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "io/scan_io.h"
#include "mapping/geometry/voxel.h"
#include "mapping/hybrid/internal.h"
#include "mapping/hybrid/pass.h"
#include "mapping/testing/hybrid_lab.h"

namespace hybridmap::mapping {
namespace {

using core::YawOf;

double Deg(double rad) { return rad * 180 / M_PI; }

// Points of `pts` inside the truth's box (model frame: origin at the bottom centre), grown by
// `margin`, above the floor band.
int InBox(const internal::Points& pts, const sim::ObjectTruth& t, double margin) {
  const Eigen::Isometry3d inv =
      (Eigen::Translation3d(t.position) * t.rotation).inverse(Eigen::Isometry);
  const Eigen::Vector3d half = 0.5 * t.size_m.cast<double>();
  int n = 0;
  for (const Eigen::Vector3f& p : pts) {
    if (p.z() < 0.03f) continue;
    const Eigen::Vector3d q = inv * p.cast<double>();
    if (std::abs(q.x()) <= half.x() + margin && std::abs(q.y()) <= half.y() + margin &&
        q.z() >= -margin && q.z() <= t.size_m.z() + margin) {
      ++n;
    }
  }
  return n;
}

int Main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  testing::SimulatedMapOptions mo;
  mo.scene_path = HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json";
  bool all = false;
  std::string points_path;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--east") {
      mo.stops_per_route = {0, 0, 8};
      mo.crop = Eigen::AlignedBox2d(Eigen::Vector2d(18.2, 0.0), Eigen::Vector2d(30.0, 15.0));
    } else if (a == "--all") {
      all = true;
    } else if (a == "--points" && i + 1 < argc) {
      points_path = argv[++i];
    } else {
      std::fprintf(stderr, "unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  absl::StatusOr<testing::SimulatedMap> map = testing::SimulateMap(mo);
  absl::StatusOr<RecognitionLibrary> library =
      RecognitionLibrary::Load(HYBRIDMAP_SOURCE_DIR "/models");
  if (!map.ok() || !library.ok()) {
    std::fprintf(stderr, "%s %s\n", map.status().ToString().c_str(),
                 library.status().ToString().c_str());
    return 1;
  }
  if (!points_path.empty()) {
    absl::StatusOr<core::PointCloud> points = io::ReadScanFile(points_path);
    if (!points.ok()) {
      std::fprintf(stderr, "%s\n", points.status().ToString().c_str());
      return 1;
    }
    map->points = *std::move(points);
  }
  HybridOptions o;
  for (const core::Pose& p : map->sensor_poses) o.viewpoints.push_back(p.translation.cast<float>());
  HybridStats st;
  absl::StatusOr<core::HybridMap> hybrid = BuildHybridMap(map->points, *library, o, &st);
  if (!hybrid.ok()) {
    std::fprintf(stderr, "%s\n", hybrid.status().ToString().c_str());
    return 1;
  }
  std::printf("full pass %.2f s (recognition %.2f s summed), %d clusters, %d objects\n", st.total_s,
              st.recognition_s, st.clusters, st.objects);
  const testing::ObjectScore os = testing::ScoreObjects(hybrid->objects, map->objects, *library);
  for (const std::string& l : os.lines) std::printf("  %s\n", l.c_str());
  std::printf(
      "precision %.3f recall %.3f (%d of %d), %d on distractors; yaw max %.2f median %.2f\n",
      os.precision, os.recall, os.true_positives, os.truth_library, os.distractors_labelled,
      os.max_yaw_error_deg, os.median_yaw_error_deg);

  const internal::Points points = VoxelDownsample(map->points, o.leaf_m).points;
  const internal::Recogniser recogniser(*library, o, hybrid->planes, points);
  double floor_z = 0;
  for (const core::StructurePlane& p : hybrid->planes) {
    if (p.kind == core::PlaneKind::kFloor) floor_z = -p.coefficients(3);
  }
  for (const sim::ObjectTruth& t : map->objects) {
    const double truth_yaw = YawOf(t.rotation);
    // The score's verdict on it ("ok     <id> (...): position error .., yaw error .." or MISSED).
    bool fine = !t.in_library;
    for (const std::string& l : os.lines) {
      double e = 0, y = 0;
      const std::string head = "ok     " + t.id + " (";
      if (l.rfind(head, 0) == 0 && l.find("): position error") != std::string::npos &&
          std::sscanf(l.c_str() + l.find("error") + 6, "%lf m, yaw error %lf", &e, &y) == 2) {
        fine = e <= 0.05 && y <= 5.0;
      }
    }
    std::string detections;
    for (const core::ObjectInstance& d : hybrid->objects) {
      const double e = (d.pose.translation - t.position).head<2>().norm();
      if (e > 0.5) continue;
      char buf[160];
      std::snprintf(buf, sizeof buf, " [%s at %.3f m, dyaw %.1f]", d.model_id.c_str(), e,
                    Deg(std::remainder(YawOf(d.pose.rotation) - truth_yaw, 2 * M_PI)));
      detections += buf;
      if (!t.in_library) fine = false;
    }
    if (fine && !all) continue;
    const int map_in = InBox(points, t, 0.03);
    std::printf("\n== %s (%s%s) at %.2f %.2f yaw %.0f: %d map points in its box; detected:%s\n",
                t.id.c_str(), t.model_id.c_str(), t.in_library ? "" : ", distractor",
                t.position.x(), t.position.y(), Deg(truth_yaw), map_in,
                detections.empty() ? " none" : detections.c_str());
    for (const core::StructurePlane& p : hybrid->planes) {
      if (p.kind != core::PlaneKind::kWall) continue;
      const double dist = p.coefficients.head<3>().dot(t.position) + p.coefficients(3);
      if (std::abs(dist) > 3.0) continue;
      Eigen::AlignedBox3f ob;
      for (const Eigen::Vector3f& q : p.outline) ob.extend(q);
      std::printf("   wall %llu at %.2f m: outline %.2f %.2f %.2f .. %.2f %.2f %.2f\n",
                  static_cast<unsigned long long>(p.id), dist, ob.min().x(), ob.min().y(),
                  ob.min().z(), ob.max().x(), ob.max().y(), ob.max().z());
    }
    const core::Cluster* main = nullptr;
    int main_in = 0;
    for (const core::Cluster& c : hybrid->clusters) {
      const int n = InBox(c.points, t, 0.03);
      if (n == 0) continue;
      Eigen::AlignedBox3f b;
      for (const Eigen::Vector3f& p : c.points) b.extend(p);
      std::printf("   cluster %llu: %d of its %zu points in the box; extent %.2f x %.2f x %.2f\n",
                  static_cast<unsigned long long>(c.id), n, c.points.size(), b.sizes().x(),
                  b.sizes().y(), b.sizes().z());
      if (n > main_in) {
        main_in = n;
        main = &c;
      }
    }
    if (main == nullptr) {
      std::printf("   CAUSE: no cluster (structure took it, or below the minimum size)\n");
      continue;
    }
    const internal::Points normals = internal::EstimateNormals(main->points, o.normal_radius_m);
    std::vector<core::ObjectInstance> found;
    internal::RecognitionTrace trace;
    recogniser.Recognise(main->points, normals, main->id, floor_z, &found, &trace);
    if (!trace.note.empty()) std::printf("   note: %s\n", trace.note.c_str());
    int rank = 0;
    for (const internal::RecognitionTrace::Candidate& c : trace.candidates) {
      ++rank;
      if (rank <= 4 || c.model_id == t.model_id) {
        std::printf("   vfh #%d %s %.3f%s%s\n", rank, c.model_id.c_str(), c.vfh_distance,
                    c.fits ? "" : " (size gate)", c.searched ? " searched" : "");
      }
    }
    for (const internal::RecognitionTrace::Hypothesis& h : trace.hypotheses) {
      const bool own = h.model_id == t.model_id;
      if (!own && !h.accepted) continue;
      const double e = std::hypot(h.x - t.position.x(), h.y - t.position.y());
      std::printf(
          "   %s %s: error %.3f m dyaw %.1f; coverage %.2f explained %d box %d (precision "
          "%.2f) spill %d rmse %.3f fitness %.2f wall %.3f%s\n",
          h.accepted ? "ACCEPTED" : "hyp     ", h.model_id.c_str(), e,
          Deg(std::remainder(h.yaw - truth_yaw, 2 * M_PI)), h.coverage, h.explained, h.in_box,
          h.in_box ? static_cast<double>(h.explained) / h.in_box : 0.0, h.spill, h.rmse, h.fitness,
          h.wall_penetration, h.kept ? "" : " (coverage gate)");
    }
  }
  return 0;
}

}  // namespace
}  // namespace hybridmap::mapping

int main(int argc, char** argv) { return hybridmap::mapping::Main(argc, argv); }
