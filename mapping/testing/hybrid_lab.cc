#include "mapping/testing/hybrid_lab.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <unordered_set>
#include <utility>

#include "absl/strings/str_format.h"
#include "core/stats.h"
#include "mapping/geometry/voxel.h"
#include "sim/simulation.h"

namespace hybridmap::mapping::testing {
namespace {

using core::Median;

using core::YawOf;

// Smallest rotation about z (22.5° … 180°, or 360° = none) that maps the model's surface onto
// itself: 95 % of the rotated samples land on an occupied 2 cm voxel (or a neighbour). 0 for a
// surface of revolution (a round dustbin), whose yaw is not observable: it maps onto itself at
// 22.5° and at 33.75°, which only a prism of 32 or more sides (as good as round) does.
double SymmetryPeriodRad(const RecognitionModel& model) {
  constexpr double kCell = 0.02;
  auto key = [](const Eigen::Vector3i& c) {
    return (static_cast<int64_t>(c.x()) << 42) ^ (static_cast<int64_t>(c.y() & 0x1fffff) << 21) ^
           (c.z() & 0x1fffff);
  };
  std::unordered_set<int64_t> occupied;
  for (const Eigen::Vector3f& p : model.surface_points) {
    occupied.insert(key((p.cast<double>() / kCell).array().floor().cast<int>()));
  }
  auto maps = [&](double angle) {
    const Eigen::AngleAxisd r(angle, Eigen::Vector3d::UnitZ());
    size_t hits = 0;
    for (const Eigen::Vector3f& p : model.surface_points) {
      const Eigen::Vector3i c = ((r * p.cast<double>()) / kCell).array().floor().cast<int>();
      bool hit = false;
      for (int dx = -1; dx <= 1 && !hit; ++dx)
        for (int dy = -1; dy <= 1 && !hit; ++dy)
          hit = occupied.count(key(c + Eigen::Vector3i(dx, dy, 0))) > 0;
      hits += hit ? 1 : 0;
    }
    return hits >= 0.95 * model.surface_points.size();
  };
  if (maps(M_PI / 8) && maps(3 * M_PI / 16)) return 0;
  for (double period : {M_PI / 8, M_PI / 6, M_PI / 4, M_PI / 3, M_PI / 2, M_PI}) {
    if (maps(period)) return period;
  }
  return 2 * M_PI;
}

}  // namespace

absl::StatusOr<SimulatedMap> SimulateMap(const SimulatedMapOptions& options) {
  SimulatedMap out;
  absl::StatusOr<sim::Scene> scene = sim::LoadScene(options.scene_path);
  if (!scene.ok()) return scene.status();
  out.scene = *scene;
  auto inside = [&](const Eigen::Vector3d& p) {
    return options.crop.isEmpty() || options.crop.contains(p.head<2>());
  };
  for (size_t route = 0; route < options.stops_per_route.size(); ++route) {
    if (options.stops_per_route[route] <= 0) continue;
    sim::SimulationOptions so;
    so.stops = options.stops_per_route[route];
    so.robot = static_cast<int>(route);
    so.seed = options.seed;
    absl::StatusOr<std::unique_ptr<sim::Simulator>> simulator = sim::Simulator::Create(*scene, so);
    if (!simulator.ok()) return simulator.status();
    if (out.objects.empty()) {
      for (const sim::ObjectTruth& o : (*simulator)->objects()) {
        if (inside(o.position)) out.objects.push_back(o);
      }
    }
    for (int i = 0; i < (*simulator)->num_scans(); ++i) {
      absl::StatusOr<sim::SimulatedScan> scan = (*simulator)->Scan(i);
      if (!scan.ok()) return scan.status();
      const core::Pose sensor = scan->truth * (*simulator)->extrinsic();
      const Eigen::Isometry3f t = sensor.ToIsometry().cast<float>();
      core::PointCloud in_map;
      for (const Eigen::Vector3f& p : scan->cloud.points) {
        const Eigen::Vector3f q = t * p;
        if (inside(q.cast<double>())) in_map.points.push_back(q);
      }
      out.points.points.insert(out.points.points.end(), in_map.points.begin(), in_map.points.end());
      out.scans.push_back(std::move(in_map));
      out.sensor_poses.push_back(sensor);
    }
  }
  return out;
}

ObjectScore ScoreObjects(const std::vector<core::ObjectInstance>& detected,
                         const std::vector<sim::ObjectTruth>& truth,
                         const RecognitionLibrary& library) {
  constexpr double kMatchM = 0.5;
  ObjectScore s;
  s.detected = static_cast<int>(detected.size());
  for (const sim::ObjectTruth& t : truth) s.truth_library += t.in_library ? 1 : 0;
  std::vector<int> match(truth.size(), -1);
  std::vector<char> used(detected.size(), 0);
  // Nearest pairs first.
  std::vector<std::tuple<double, size_t, size_t>> pairs;
  for (size_t d = 0; d < detected.size(); ++d) {
    for (size_t t = 0; t < truth.size(); ++t) {
      if (!truth[t].in_library || truth[t].model_id != detected[d].model_id) continue;
      const double e = (detected[d].pose.translation - truth[t].position).head<2>().norm();
      if (e <= kMatchM) pairs.emplace_back(e, d, t);
    }
  }
  std::sort(pairs.begin(), pairs.end());
  for (const auto& [e, d, t] : pairs) {
    if (used[d] || match[t] >= 0) continue;
    used[d] = 1;
    match[t] = static_cast<int>(d);
  }
  std::vector<double> pos, yaw;
  for (size_t t = 0; t < truth.size(); ++t) {
    if (!truth[t].in_library) continue;
    if (match[t] < 0) {
      s.lines.push_back(absl::StrFormat("MISSED %s (%s) at %.2f %.2f", truth[t].id,
                                        truth[t].model_id, truth[t].position.x(),
                                        truth[t].position.y()));
      continue;
    }
    const core::ObjectInstance& d = detected[match[t]];
    const double e = (d.pose.translation - truth[t].position).norm();
    double period = 2 * M_PI;
    if (const RecognitionModel* m = library.Find(d.model_id)) period = SymmetryPeriodRad(*m);
    double dy = period > 0
                    ? std::remainder(YawOf(d.pose.rotation) - YawOf(truth[t].rotation), period)
                    : 0.0;
    dy = std::abs(dy) * 180 / M_PI;
    pos.push_back(e);
    yaw.push_back(dy);
    ++s.true_positives;
    s.lines.push_back(
        absl::StrFormat("ok     %s (%s): position error %.3f m, yaw error %.2f deg "
                        "(symmetry %.0f deg), confidence %.2f",
                        truth[t].id, truth[t].model_id, e, dy, period * 180 / M_PI, d.confidence));
  }
  for (size_t d = 0; d < detected.size(); ++d) {
    if (used[d]) continue;
    std::string on = "nothing";
    for (const sim::ObjectTruth& t : truth) {
      if ((detected[d].pose.translation - t.position).head<2>().norm() <= kMatchM) {
        on = t.id;
        if (!t.in_library) ++s.distractors_labelled;
        break;
      }
    }
    s.lines.push_back(absl::StrFormat("FALSE  %s at %.2f %.2f yaw %.1f (on %s)",
                                      detected[d].model_id, detected[d].pose.translation.x(),
                                      detected[d].pose.translation.y(),
                                      YawOf(detected[d].pose.rotation) * 180 / M_PI, on));
  }
  s.precision = s.detected ? static_cast<double>(s.true_positives) / s.detected : 0;
  s.recall = s.truth_library ? static_cast<double>(s.true_positives) / s.truth_library : 0;
  for (double e : pos) s.max_position_error_m = std::max(s.max_position_error_m, e);
  for (double e : yaw) s.max_yaw_error_deg = std::max(s.max_yaw_error_deg, e);
  s.median_position_error_m = Median(pos);
  s.median_yaw_error_deg = Median(yaw);
  return s;
}

StructureScore ScoreStructure(const std::vector<core::StructurePlane>& planes,
                              const sim::Scene& scene) {
  StructureScore s;
  // True wall faces: both sides of every wall's centre line.
  struct Face {
    Eigen::Vector2d n;
    double d;  // n·p + d = 0
  };
  std::vector<Face> faces;
  for (const sim::Wall& w : scene.walls) {
    const Eigen::Vector2d dir = (w.to - w.from).normalized();
    const Eigen::Vector2d n(-dir.y(), dir.x());
    for (double side : {-1.0, 1.0}) {
      const Eigen::Vector2d p = w.from + side * 0.5 * w.thickness_m * n;
      faces.push_back({n, -n.dot(p)});
    }
  }
  std::vector<double> ceiling_truth;
  for (const sim::CeilingRegion& c : scene.ceilings) ceiling_truth.push_back(c.height_m);
  std::sort(ceiling_truth.begin(), ceiling_truth.end());
  ceiling_truth.erase(std::unique(ceiling_truth.begin(), ceiling_truth.end()), ceiling_truth.end());
  s.ceilings_expected = static_cast<int>(ceiling_truth.size());
  std::vector<char> ceiling_hit(ceiling_truth.size(), 0);
  for (const core::StructurePlane& p : planes) {
    const double height = -p.coefficients(3) / p.coefficients(2);
    if (p.kind == core::PlaneKind::kFloor) {
      s.floor_found = true;
      s.floor_error_m = std::max(s.floor_error_m, std::abs(height));
      s.lines.push_back(
          absl::StrFormat("floor   id %d at z %.4f m, %d inliers", p.id, height, p.inliers.size()));
    } else if (p.kind == core::PlaneKind::kCeiling) {
      size_t best = 0;
      for (size_t k = 0; k < ceiling_truth.size(); ++k) {
        if (std::abs(ceiling_truth[k] - height) < std::abs(ceiling_truth[best] - height)) best = k;
      }
      const double e = ceiling_truth.empty() ? 1e9 : std::abs(ceiling_truth[best] - height);
      if (e <= 0.05) ceiling_hit[best] = 1;
      s.max_ceiling_error_m = std::max(s.max_ceiling_error_m, e);
      s.lines.push_back(absl::StrFormat("ceiling id %d at z %.4f m (error %.4f), %d inliers", p.id,
                                        height, e, p.inliers.size()));
    } else {
      ++s.walls;
      const Eigen::Vector2d n = p.coefficients.head<2>().normalized();
      double best_angle = 180, best_offset = 1e9;
      for (const Face& f : faces) {
        const double angle = std::acos(std::min(1.0, std::abs(n.dot(f.n)))) * 180 / M_PI;
        const double sign = n.dot(f.n) >= 0 ? 1 : -1;
        const double offset =
            std::abs(p.coefficients(3) / p.coefficients.head<2>().norm() - sign * f.d);
        if (angle < 5 && offset < best_offset) {
          best_offset = offset;
          best_angle = angle;
        } else if (best_offset > 1e8) {
          best_angle = std::min(best_angle, angle);
        }
      }
      s.max_wall_angle_deg = std::max(s.max_wall_angle_deg, best_angle);
      s.max_wall_offset_m = std::max(s.max_wall_offset_m, best_offset);
      s.lines.push_back(absl::StrFormat(
          "wall    id %d normal (%.3f %.3f) d %.3f: angle %.3f deg, "
          "offset %.3f m to the nearest true face, %d inliers",
          p.id, n.x(), n.y(), p.coefficients(3), best_angle, best_offset, p.inliers.size()));
    }
  }
  for (char h : ceiling_hit) s.ceilings_found += h;
  return s;
}

std::vector<Eigen::AlignedBox3f> NewVoxelCells(const core::PointCloud& before,
                                               const core::PointCloud& scan, double leaf_m,
                                               double cell_m, const Eigen::Vector3f& origin,
                                               double range_m) {
  const float inv = static_cast<float>(1.0 / leaf_m);
  std::unordered_set<int64_t> old_voxels;
  for (const Eigen::Vector3f& p : before.points) old_voxels.insert(VoxelKeyOf(p, inv));
  std::map<std::pair<int64_t, int64_t>, Eigen::AlignedBox3f> cells;
  for (const Eigen::Vector3f& p : scan.points) {
    if ((p - origin).head<2>().norm() > range_m || old_voxels.count(VoxelKeyOf(p, inv))) continue;
    const std::pair<int64_t, int64_t> c(static_cast<int64_t>(std::floor(p.x() / cell_m)),
                                        static_cast<int64_t>(std::floor(p.y() / cell_m)));
    Eigen::AlignedBox3f& box = cells[c];
    if (box.isEmpty()) {
      const Eigen::Vector3f lo(static_cast<float>(c.first * cell_m),
                               static_cast<float>(c.second * cell_m), p.z());
      box = Eigen::AlignedBox3f(
          lo, lo + Eigen::Vector3f(static_cast<float>(cell_m), static_cast<float>(cell_m), 0));
    }
    box.extend(p);
  }
  std::vector<Eigen::AlignedBox3f> out;
  for (const auto& [c, box] : cells) out.push_back(box);
  return out;
}

HybridDifference CompareHybridMaps(const core::HybridMap& a, const core::HybridMap& b,
                                   const RecognitionLibrary& library) {
  HybridDifference d;
  std::vector<char> used(b.planes.size(), 0);
  for (const core::StructurePlane& p : a.planes) {
    int best = -1;
    double best_offset = 0.05;
    for (size_t k = 0; k < b.planes.size(); ++k) {
      const core::StructurePlane& q = b.planes[k];
      const double cosine = std::min(1.0, p.coefficients.head<3>().dot(q.coefficients.head<3>()));
      const double offset = std::abs(p.coefficients(3) - q.coefficients(3));
      if (used[k] || q.kind != p.kind || cosine < std::cos(3 * M_PI / 180) ||
          offset > best_offset) {
        continue;
      }
      best = static_cast<int>(k);
      best_offset = offset;
    }
    if (best < 0) {
      ++d.unmatched_planes;
      d.lines.push_back(absl::StrFormat("plane %d (kind %d, d %.3f) only in the first map", p.id,
                                        static_cast<int>(p.kind), p.coefficients(3)));
      continue;
    }
    used[best] = 1;
    const double cosine =
        std::min(1.0, p.coefficients.head<3>().dot(b.planes[best].coefficients.head<3>()));
    d.max_plane_angle_deg = std::max(d.max_plane_angle_deg, std::acos(cosine) * 180 / M_PI);
    d.max_plane_offset_m = std::max(d.max_plane_offset_m, best_offset);
  }
  for (size_t k = 0; k < b.planes.size(); ++k) {
    if (used[k]) continue;
    ++d.unmatched_planes;
    d.lines.push_back(absl::StrFormat("plane %d (kind %d, d %.3f) only in the second map",
                                      b.planes[k].id, static_cast<int>(b.planes[k].kind),
                                      b.planes[k].coefficients(3)));
  }
  std::vector<char> taken(b.objects.size(), 0);
  for (const core::ObjectInstance& o : a.objects) {
    int best = -1;
    double best_m = 0.10;
    for (size_t k = 0; k < b.objects.size(); ++k) {
      const double m = (b.objects[k].pose.translation - o.pose.translation).norm();
      if (taken[k] || b.objects[k].model_id != o.model_id || m > best_m) continue;
      best = static_cast<int>(k);
      best_m = m;
    }
    if (best < 0) {
      ++d.unmatched_objects;
      d.lines.push_back(absl::StrFormat("object %s (%s) at %.2f %.2f only in the first map", o.id,
                                        o.model_id, o.pose.translation.x(),
                                        o.pose.translation.y()));
      continue;
    }
    taken[best] = 1;
    const RecognitionModel* model = library.Find(o.model_id);
    const double period = model ? SymmetryPeriodRad(*model) : 2 * M_PI;
    const double yaw = std::abs(
        std::remainder(YawOf(o.pose.rotation) - YawOf(b.objects[best].pose.rotation), period));
    d.max_object_position_m = std::max(d.max_object_position_m, best_m);
    d.max_object_yaw_deg = std::max(d.max_object_yaw_deg, yaw * 180 / M_PI);
  }
  for (size_t k = 0; k < b.objects.size(); ++k) {
    if (taken[k]) continue;
    ++d.unmatched_objects;
    d.lines.push_back(absl::StrFormat("object %s (%s) at %.2f %.2f only in the second map",
                                      b.objects[k].id, b.objects[k].model_id,
                                      b.objects[k].pose.translation.x(),
                                      b.objects[k].pose.translation.y()));
  }
  return d;
}

}  // namespace hybridmap::mapping::testing
