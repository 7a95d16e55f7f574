#include "mapping/registration/scan_registrar.h"

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <unordered_set>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/parallel_for.h"
#include "core/pose.h"
#include "mapping/geometry/ate.h"
#include "mapping/geometry/correlative_search.h"
#include "mapping/geometry/planar_laser.h"
#include "mapping/geometry/point_index.h"
#include "mapping/geometry/voxel.h"
#include "mapping/internal/pcl_util.h"
#include "mapping/registration/local_map.h"
#include "mapping/registration/matchers/matcher.h"
#include "mapping/registration/preprocess.h"
#include "mapping/registration/session_localiser.h"

namespace hybridmap::mapping {
namespace {

using Clock = std::chrono::steady_clock;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

// Local-map block edge: a radius query touches (2r/block)³ blocks at most.
constexpr double kLocalMapBlockM = 2.0;
// Rotations in correction coordinates count as metres at this lever arm (see Information).
constexpr double kDegeneracyLengthM = 3.0;
// Verification starts turn the answer by at most ± half this.
constexpr double kMaxVerifyTurnRad = 0.3;
// A verification start competes with the answer when it converges elsewhere explaining at least
// this share of the answer's inlier ratio; the answer must be reached from at least
// kMinAgreeingStarts starts (the answer reproduced, not a one-off).
constexpr double kCompetingInlierShare = 0.9;
constexpr int kMinAgreeingStarts = 2;
// Starts that end within this × verify_agree_* of the answer are in its basin, short of it.
constexpr double kDistinctBasins = 3.0;
// Of the paired registration points, at most this many count as independent measurements in a
// registration's posterior covariance.
constexpr int kMaxIndependentRows = 100;
// A registration point is tight on its map plane within this distance (a few σ of the sensor's
// range noise plus the plane's own fit).
constexpr double kTightPlaneResidualM = 0.03;

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

bool IsFinite(const core::Pose& pose) {
  return pose.translation.allFinite() && pose.rotation.coeffs().allFinite() &&
         pose.rotation.norm() > 0.5;
}

Eigen::Matrix4f ToMatrix(const core::Pose& pose) {
  return pose.ToIsometry().matrix().cast<float>();
}

core::Pose FromMatrix(const Eigen::Matrix4f& matrix) {
  Eigen::Isometry3d iso = Eigen::Isometry3d::Identity();
  // Re-orthonormalise: float matrices from the matchers drift slightly off SO(3).
  const Eigen::Matrix3d r = matrix.block<3, 3>(0, 0).cast<double>();
  iso.linear() = Eigen::Quaterniond(r).normalized().toRotationMatrix();
  iso.translation() = matrix.block<3, 1>(0, 3).cast<double>();
  return core::Pose::FromIsometry(iso);
}

core::PointCloud Transform(const core::PointCloud& cloud, const core::Pose& pose) {
  const Eigen::Matrix3f r = pose.rotation.toRotationMatrix().cast<float>();
  const Eigen::Vector3f t = pose.translation.cast<float>();
  core::PointCloud out;
  out.points.reserve(cloud.size());
  for (const Eigen::Vector3f& p : cloud.points) out.points.push_back(r * p + t);
  out.intensity = cloud.intensity;
  return out;
}

using core::YawOf;

// `pose` with the height, roll and pitch of `tilt`: rotation Rz(yaw of pose) · Rz(yaw of tilt)ᵀ ·
// R(tilt), translation (x, y of pose, z of tilt).
core::Pose WithTiltOf(const core::Pose& pose, const core::Pose& tilt) {
  core::Pose out = pose;
  out.rotation =
      (Eigen::AngleAxisd(YawOf(pose.rotation) - YawOf(tilt.rotation), Eigen::Vector3d::UnitZ()) *
       tilt.rotation)
          .normalized();
  out.translation.z() = tilt.translation.z();
  return out;
}

// planar_odometry: the registered sensor pose `sensor` levelled onto the odometry's height, roll
// and pitch about the sensor, as the base pose. The registration's tilt correction turns about
// the sensor (its points are measured from there), so its x, y and yaw are kept there; levelling
// about the base instead would move the base by the mast's lever arm times the tilt (1.4 m ×
// 1 mrad = 1.4 mm), which the next guess carries on, frame after frame.
core::Pose LevelAboutSensor(const core::Pose& sensor, const core::Pose& odometry,
                            const core::Pose& extrinsic) {
  core::Pose level = WithTiltOf(sensor * extrinsic.Inverse(), odometry);
  const Eigen::Vector3d at = (level * extrinsic).translation;
  level.translation.x() += sensor.translation.x() - at.x();
  level.translation.y() += sensor.translation.y() - at.y();
  return level;
}

// Points within `radius_m` of the sensor origin (sensor frame), at most `max_points` of them (an
// even stride, so the whole field of view stays represented).
core::PointCloud CropRange(const core::PointCloud& cloud, double radius_m, int max_points) {
  const float radius_sq = static_cast<float>(radius_m * radius_m);
  core::PointCloud within;
  for (const Eigen::Vector3f& p : cloud.points) {
    if (p.squaredNorm() <= radius_sq) within.points.push_back(p);
  }
  const size_t limit = static_cast<size_t>(max_points);
  if (within.size() <= limit) return within;
  core::PointCloud out;
  out.points.reserve(limit);
  const double stride = static_cast<double>(within.size()) / static_cast<double>(limit);
  for (size_t i = 0; i < limit; ++i) {
    out.points.push_back(within.points[static_cast<size_t>(static_cast<double>(i) * stride)]);
  }
  return out;
}

// Back-face culling of a submap seen from `center`: a point whose local plane (PCA over its
// kBackFaceNeighbours nearest neighbours) was observed from the other side than `center` is on a
// surface facing away, which the scan cannot contain (the corridor face of a wall, seen from the
// hall). Points on non-planar or grazing neighbourhoods are kept.
constexpr size_t kBackFaceNeighbours = 10;
constexpr float kMaxFlatness = 0.15f;  // λ0 / λ1
constexpr float kMinSide = 0.1f;       // |cos| between normal and view / direction to center
// Fewer points than this per thread: not worth a thread (its start costs ~50 µs).
constexpr size_t kMinPointsPerThread = 4096;
// Fewer neighbours than this: no local plane for the back-face test (nor a wall normal); fewer
// kept neighbours than kMinFitPoints: no fitted normal.
constexpr size_t kMinPlanePoints = 5;
constexpr size_t kMinFitPoints = 3;

// Whether a local plane is flat: λ0 < kMaxFlatness·λ1.
bool IsPlanar(const LocalPlane& plane) {
  return plane.eigenvalues(0) < kMaxFlatness * plane.eigenvalues(1);
}

// CullBackFaces' steps. The k nearest (closest first) of every point of `cloud` into
// `neighbours` (k entries per point, `neighbour_count` of them used), and the normal of the
// local plane over its kBackFaceNeighbours nearest into `planes` where it is planar (zero where
// not, or with fewer than kMinPlanePoints of them). Every pass writes only the entries of its
// own points: the threads' chunks never share one.
void PlanarNeighbourhoods(const PointIndex& tree, const std::vector<Eigen::Vector3f>& cloud,
                          size_t k, int threads, std::vector<uint32_t>* neighbours,
                          std::vector<uint8_t>* neighbour_count,
                          std::vector<Eigen::Vector3f>* planes) {
  neighbours->assign(cloud.size() * k, 0);
  neighbour_count->assign(cloud.size(), 0);
  planes->assign(cloud.size(), Eigen::Vector3f::Zero());
  core::ParallelFor(
      cloud.size(), threads, kMinPointsPerThread, [&](size_t begin, size_t end, size_t /*chunk*/) {
        std::vector<size_t> found;
        std::vector<float> distances;
        std::vector<size_t> subset;
        for (size_t i = begin; i < end; ++i) {
          const size_t n = tree.Knn(cloud[i], k, &found, &distances);
          (*neighbour_count)[i] = static_cast<uint8_t>(n);
          for (size_t j = 0; j < n; ++j) {
            (*neighbours)[i * k + j] = static_cast<uint32_t>(found[j]);
          }
          const size_t planar_count = std::min(n, kBackFaceNeighbours);
          if (planar_count < kMinPlanePoints) continue;
          subset.assign(found.begin(), found.begin() + static_cast<ptrdiff_t>(planar_count));
          const LocalPlane plane = FitLocalPlane(tree, subset);
          if (IsPlanar(plane)) (*planes)[i] = plane.normal;
        }
      });
}

// Per point of `cloud`: whether it is kept, i.e. its plane (`planes`, zero: not planar, kept)
// is not seen from the other side from `center` than from where it was observed (`views`).
std::vector<char> FrontFacing(const std::vector<Eigen::Vector3f>& cloud,
                              const std::vector<Eigen::Vector3f>& planes,
                              const std::vector<Eigen::Vector3f>& views,
                              const Eigen::Vector3d& center) {
  const Eigen::Vector3f c = center.cast<float>();
  std::vector<char> keep(cloud.size(), 1);
  for (size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3f& normal = planes[i];
    if (normal.squaredNorm() < 0.5f) continue;  // not planar: kept
    const float view_norm = views[i].norm();
    const float side_seen = view_norm > 0.0f ? normal.dot(views[i]) / view_norm : 0.0f;
    const float side_now = normal.dot((c - cloud[i]).normalized());
    keep[i] = !(std::abs(side_seen) > kMinSide && std::abs(side_now) > kMinSide &&
                side_seen * side_now < 0.0f);
  }
  return keep;
}

// The fitted normals by point (see CullBackFaces): over those of each kept point's
// `fit_neighbours` nearest (`neighbours`, `neighbour_count`: PlanarNeighbourhoods') that are
// kept too, where there are at least kMinFitPoints of them; zero elsewhere.
std::vector<Eigen::Vector3f> FittedNormals(const PointIndex& tree, const std::vector<char>& keep,
                                           const std::vector<uint32_t>& neighbours,
                                           const std::vector<uint8_t>& neighbour_count, size_t k,
                                           size_t fit_neighbours, int threads) {
  std::vector<Eigen::Vector3f> fitted_all(keep.size(), Eigen::Vector3f::Zero());
  core::ParallelFor(keep.size(), threads, kMinPointsPerThread,
                    [&](size_t begin, size_t end, size_t /*chunk*/) {
                      std::vector<size_t> subset;
                      for (size_t i = begin; i < end; ++i) {
                        if (!keep[i]) continue;
                        subset.clear();
                        const size_t n = std::min<size_t>(neighbour_count[i], fit_neighbours);
                        for (size_t j = 0; j < n; ++j) {
                          if (keep[neighbours[i * k + j]]) subset.push_back(neighbours[i * k + j]);
                        }
                        if (subset.size() >= kMinFitPoints) {
                          fitted_all[i] = FitLocalPlane(tree, subset).normal;
                        }
                      }
                    });
  return fitted_all;
}

// Back-face culling, and the kept points' normals from one k-nearest search per point (the
// costliest part of a submap rebuild). `normals`: over the kBackFaceNeighbours nearest, zero
// where that neighbourhood is not planar or has fewer than kMinPlanePoints points. `fitted` (when
// not null): over those of the `fit_neighbours` nearest that were kept too (a back face's points
// would bend a thin wall's normals), for every kept point with at least kMinFitPoints of them,
// corners too; zero otherwise. The point-to-plane ICP's target normals.
core::PointCloud CullBackFaces(const core::PointCloud& submap,
                               const std::vector<Eigen::Vector3f>& views,
                               const Eigen::Vector3d& center, size_t fit_neighbours, int threads,
                               std::vector<Eigen::Vector3f>* normals,
                               std::vector<Eigen::Vector3f>* fitted) {
  normals->clear();
  if (fitted != nullptr) fitted->clear();
  const std::vector<Eigen::Vector3f>& cloud = submap.points;
  PointIndex tree;
  tree.Build(cloud);
  const size_t k =
      fitted != nullptr ? std::max(kBackFaceNeighbours, fit_neighbours) : kBackFaceNeighbours;
  // Each point's k nearest (closest first), kept for the fitted normals.
  std::vector<uint32_t> neighbours;
  std::vector<uint8_t> neighbour_count;
  std::vector<Eigen::Vector3f> planes;
  PlanarNeighbourhoods(tree, cloud, k, threads, &neighbours, &neighbour_count, &planes);
  const std::vector<char> keep = FrontFacing(cloud, planes, views, center);
  // The fitted normals over the kept neighbours, by point, then compacted with the kept points.
  std::vector<Eigen::Vector3f> fitted_all;
  if (fitted != nullptr) {
    fitted_all = FittedNormals(tree, keep, neighbours, neighbour_count, k, fit_neighbours, threads);
  }
  core::PointCloud out;
  out.points.reserve(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (!keep[i]) continue;
    out.points.push_back(cloud[i]);
    normals->push_back(planes[i]);
    if (fitted != nullptr) fitted->push_back(fitted_all[i]);
  }
  return out;
}

// Manhattan heading (options.manhattan_heading). A wall normal is within kWallMaxNormalZ of
// horizontal in the map frame; its yaw φ counts modulo 90°, as the angle 4φ on the circle.
constexpr float kWallMaxNormalZ = 0.2f;
constexpr double kManhattanInlierRad = 0.05;  // of the walls' common offset (~3°)
constexpr int kManhattanMinWalls = 20;
constexpr double kManhattanMinInlierShare = 0.3;

constexpr size_t kManhattanMaxNormals = 1000;  // an even stride over the scan's points

// Unit normals (the cloud's frame) of the planar k-nearest neighbourhoods of at most
// kManhattanMaxNormals points of `cloud`, at an even stride.
std::vector<Eigen::Vector3f> PlanarNormals(const std::vector<Eigen::Vector3f>& cloud) {
  std::vector<Eigen::Vector3f> out;
  PointIndex tree;
  tree.Build(cloud);
  std::vector<size_t> found;
  std::vector<float> distances;
  const size_t stride = (cloud.size() + kManhattanMaxNormals - 1) / kManhattanMaxNormals;
  for (size_t i = 0; i < cloud.size(); i += std::max<size_t>(stride, 1)) {
    const Eigen::Vector3f& p = cloud[i];
    if (tree.Knn(p, kBackFaceNeighbours, &found, &distances) < kMinPlanePoints) continue;
    const LocalPlane plane = FitLocalPlane(tree, found);
    if (IsPlanar(plane)) out.push_back(plane.normal);
  }
  return out;
}

// The common yaw offset of the wall normals `normals` (rotated into the map frame by
// `rotation`) from the axes at `axis_rad` and every 90° from it, in (−45°, 45°]: the circular
// mean of 4(φ − axis) over the walls within kManhattanInlierRad of a first mean. False when
// fewer than kManhattanMinWalls walls agree, or they are fewer than kManhattanMinInlierShare of
// all walls (clutter, or walls of many directions).
bool ManhattanOffset(const std::vector<Eigen::Vector3f>& normals, const Eigen::Matrix3d& rotation,
                     double axis_rad, double* offset_rad) {
  std::vector<double> angles;
  angles.reserve(normals.size());
  for (const Eigen::Vector3f& n : normals) {
    const Eigen::Vector3d m = rotation * n.cast<double>();
    if (std::abs(m.z()) > kWallMaxNormalZ) continue;
    angles.push_back(core::WrapAngle(4.0 * (std::atan2(m.y(), m.x()) - axis_rad)));
  }
  if (angles.size() < static_cast<size_t>(kManhattanMinWalls)) return false;
  double s = 0.0;
  double c = 0.0;
  for (const double a : angles) {
    s += std::sin(a);
    c += std::cos(a);
  }
  const double first = std::atan2(s, c);
  s = c = 0.0;
  int inliers = 0;
  for (const double a : angles) {
    if (std::abs(core::WrapAngle(a - first)) > 4.0 * kManhattanInlierRad) continue;
    s += std::sin(a);
    c += std::cos(a);
    ++inliers;
  }
  if (inliers < kManhattanMinWalls ||
      inliers < kManhattanMinInlierShare * static_cast<double>(angles.size())) {
    return false;
  }
  *offset_rad = std::atan2(s, c) / 4.0;
  return true;
}

// The viewing cone of a scan (sensor frame): the normalised mean of its points' directions and
// the largest angle of any point from it. Half-angle π when the scan sees all around.
struct ViewCone {
  Eigen::Vector3f axis = Eigen::Vector3f::UnitX();
  float half_angle_rad = static_cast<float>(M_PI);
};

ViewCone ViewConeOf(const core::PointCloud& scan) {
  ViewCone cone;
  Eigen::Vector3f sum = Eigen::Vector3f::Zero();
  for (const Eigen::Vector3f& p : scan.points) {
    const float n = p.norm();
    if (n > 0.0f) sum += p / n;
  }
  // A mean direction shorter than this (or none): the points surround the sensor.
  if (scan.empty() || sum.norm() < 0.2f * static_cast<float>(scan.size())) return cone;
  cone.axis = sum.normalized();
  float min_cos = 1.0f;
  for (const Eigen::Vector3f& p : scan.points) {
    const float n = p.norm();
    if (n > 0.0f) min_cos = std::min(min_cos, cone.axis.dot(p) / n);
  }
  cone.half_angle_rad = std::acos(std::clamp(min_cos, -1.0f, 1.0f));
  return cone;
}

// The points of `submap` (and their views) inside `cone` placed at `sensor`, widened by
// `turn_rad` and, per point, by the angle a move of `move_m` makes at its distance: what the
// sensor can see until the next rebuild.
void KeepInCone(const ViewCone& cone, const core::Pose& sensor, double turn_rad, double move_m,
                core::PointCloud* submap, std::vector<Eigen::Vector3f>* views) {
  const float base = cone.half_angle_rad + static_cast<float>(turn_rad);
  if (base >= static_cast<float>(M_PI)) return;
  const Eigen::Vector3f axis = (sensor.rotation.cast<float>() * cone.axis).normalized();
  const Eigen::Vector3f c = sensor.translation.cast<float>();
  size_t kept = 0;
  for (size_t i = 0; i < submap->size(); ++i) {
    const Eigen::Vector3f d = submap->points[i] - c;
    const float distance = d.norm();
    const float widen = distance > static_cast<float>(move_m)
                            ? std::asin(static_cast<float>(move_m) / distance)
                            : static_cast<float>(M_PI);
    const float limit = base + widen;
    if (limit < static_cast<float>(M_PI) && axis.dot(d) < std::cos(limit) * distance) continue;
    submap->points[kept] = submap->points[i];
    (*views)[kept] = (*views)[i];
    ++kept;
  }
  submap->points.resize(kept);
  views->resize(kept);
}

}  // namespace

const char* UnregisteredReasonName(UnregisteredReason reason) {
  switch (reason) {
    case UnregisteredReason::kNone:
      return "none";
    case UnregisteredReason::kTooFewPoints:
      return "too_few_points";
    case UnregisteredReason::kEmptySubmap:
      return "empty_submap";
    case UnregisteredReason::kNotConverged:
      return "not_converged";
    case UnregisteredReason::kPoorFitness:
      return "poor_fitness";
    case UnregisteredReason::kCorrectionTooLarge:
      return "correction_too_large";
    case UnregisteredReason::kAmbiguous:
      return "ambiguous";
    case UnregisteredReason::kFreeSpaceConflict:
      return "free_space_conflict";
  }
  return "unknown";
}

class ScanRegistrar::Impl {
 public:
  // `profiles`: validated; the first is the map's, whose map-wide fields (MapWideFields) the
  // others already carry.
  explicit Impl(const std::vector<ScanRegistrarOptions>& profiles)
      : profiles_(MakeProfiles(profiles)),
        profile_(profiles_.front().get()),
        options_(&profile_->options),
        local_map_(options_->submap_leaf_m, kLocalMapBlockM) {}

  // One sensor's options and the matchers they call for.
  struct Profile {
    ScanRegistrarOptions options;
    std::unique_ptr<internal::Matcher> matcher;
    std::unique_ptr<internal::Matcher> coarse;    // null when the coarse stage is off
    std::unique_ptr<internal::Matcher> refiner;   // null when the refine stage is off
    std::unique_ptr<internal::Matcher> polisher;  // null unless polish_correspondence_m applies
    // null unless icp_hypothesis applies: the second hypothesis's matcher
    std::unique_ptr<internal::Matcher> alternative;
  };
  static std::unique_ptr<Profile> MakeProfile(const ScanRegistrarOptions& options) {
    auto p = std::make_unique<Profile>();
    p->options = options;
    internal::IcpParams icp;
    icp.max_correspondence_m = options.max_correspondence_m;
    icp.max_iterations = options.max_iterations;
    icp.transformation_epsilon = options.transformation_epsilon;
    switch (options.method) {
      case RegistrationMethod::kNdt: {
        internal::NdtParams ndt;
        ndt.resolution_m = options.ndt_resolution_m;
        ndt.step_size_m = options.ndt_step_size_m;
        ndt.max_iterations = options.max_iterations;
        ndt.transformation_epsilon = options.transformation_epsilon;
        p->matcher = internal::MakeNdtMatcher(ndt);
        break;
      }
      case RegistrationMethod::kPointToPlaneIcp:
        p->matcher = internal::MakePointToPlaneIcpMatcher(icp);
        break;
      case RegistrationMethod::kGicp:
        p->matcher = internal::MakeGicpMatcher(icp);
        break;
    }
    if (options.icp_hypothesis && !options.odometry_prior &&
        options.method != RegistrationMethod::kPointToPlaneIcp) {
      p->alternative = internal::MakePointToPlaneIcpMatcher(icp);
    }
    if (options.coarse_ndt_resolution_m > 0.0) {
      internal::NdtParams coarse;
      coarse.resolution_m = options.coarse_ndt_resolution_m;
      coarse.step_size_m = 2.0 * options.ndt_step_size_m;
      coarse.max_iterations = options.max_iterations;
      coarse.transformation_epsilon = 10.0 * options.transformation_epsilon;
      p->coarse = internal::MakeNdtMatcher(coarse);
    }
    // With the odometry prior the fine stage is our own (RefineWithOdometryPrior).
    if (options.refine_correspondence_m > 0.0 && options.refine_max_iterations > 0 &&
        !options.odometry_prior) {
      internal::IcpParams refine = icp;
      refine.max_correspondence_m = options.refine_correspondence_m;
      refine.max_iterations = options.refine_max_iterations;
      p->refiner = internal::MakePointToPlaneIcpMatcher(refine);
      if (options.polish_correspondence_m > 0.0) {
        refine.max_correspondence_m = options.polish_correspondence_m;
        p->polisher = internal::MakePointToPlaneIcpMatcher(refine);
      }
    }
    return p;
  }
  static std::vector<std::unique_ptr<Profile>> MakeProfiles(
      const std::vector<ScanRegistrarOptions>& profiles) {
    std::vector<std::unique_ptr<Profile>> out;
    for (const ScanRegistrarOptions& options : profiles) out.push_back(MakeProfile(options));
    return out;
  }

  absl::StatusOr<ScanResult> AddScan(const core::PointCloud& scan, const core::Pose& odometry,
                                     const core::Pose& extrinsic, const ScanContext& context);
  absl::StatusOr<ScanResult> AddPlanarLaserScan(const core::PointCloud& scan,
                                                const core::Pose& odometry,
                                                const core::Pose& extrinsic,
                                                const ScanContext& context);
  size_t laser_map_points() const { return laser_map_.points(); }
  void SeedLaserScan(const core::PointCloud& scan, const core::Pose& pose,
                     const core::Pose& extrinsic);
  // A laser scan's returns in the base frame, in the scan plane (PlanarLaserMap::PlanarReturns).
  std::vector<Eigen::Vector2d> LaserReturns(const core::PointCloud& scan,
                                            const core::Pose& extrinsic) const {
    std::vector<Eigen::Vector3d> base_points;
    base_points.reserve(scan.size());
    const Eigen::Isometry3d base_from_laser = extrinsic.ToIsometry();
    for (const Eigen::Vector3f& p : scan.points) {
      base_points.push_back(base_from_laser * p.cast<double>());
    }
    return laser_map_.PlanarReturns(base_points, extrinsic.translation.head<2>());
  }
  void SeedMap(const core::PointCloud& map_points, const core::Pose& last_pose,
               const core::Pose& last_odometry) {
    local_map_.Insert(map_points.points, last_pose.translation);
    AddToFootprint(map_points.points, last_pose.translation.z());
    has_map_ = !local_map_.empty();
    target_valid_ = false;
    SeedSession("", last_pose, last_odometry);
  }
  void SeedSession(const std::string& name, const core::Pose& pose, const core::Pose& odometry) {
    Session& session = sessions_[name];
    if (!session.started) {
      session.started = true;
      session.first_odometry = odometry;
    }
    session.Record(Anchor{pose, odometry, Matrix6d::Zero()}, /*live=*/true);
    session.last_scan = scans_added_;
  }

  const ScanRegistrarOptions& options(int profile) const {
    return profiles_[static_cast<size_t>(profile)]->options;
  }
  int profiles() const { return static_cast<int>(profiles_.size()); }
  // The guess of a scan taken at `odometry`: re-anchored on the session's reference scan (its
  // last registered scan, 3D or laser; for a retry the one nearest in odometry), levelled by the
  // odometry with planar_odometry. A session with no registered scan yet: its odometry as given.
  core::Pose Guess(const core::Pose& odometry) const {
    core::Pose guess = options_->reanchor_odometry && ref_ != nullptr
                           ? ref_->pose * (ref_->odometry.Inverse() * odometry)
                       : session_->localised ? session_->map_from_odom * odometry
                                             : odometry;
    return options_->planar_odometry ? WithTiltOf(guess, odometry) : guess;
  }
  // How uncertain a session with no registered scan is about its place in the map: join_sigma_m
  // / _rad (its uploaded odometry is a map pose), or, localised from its own frame, the
  // localisation's σ.
  double UnanchoredSigmaM() const {
    return session_->localised ? options_->localiser.localised_sigma_m : options_->join_sigma_m;
  }
  double UnanchoredSigmaRad() const {
    return session_->localised ? options_->localiser.localised_sigma_rad : options_->join_sigma_rad;
  }
  // Covariance of the guess (correction coordinates): the reference's plus the odometry's motion
  // since; for a session joining a map others built, UnanchoredSigma*() at its first scan (or
  // where it was localised) plus the odometry's motion since (its odometry is the only link to
  // the map frame).
  Matrix6d Predicted(const core::Pose& odometry) const {
    if (ref_ != nullptr) return ref_->covariance + MotionCovariance(Motion(odometry));
    const double tilt = options_->odometry_tilt_sigma_rad * kDegeneracyLengthM;
    Vector6d sigma;
    sigma << UnanchoredSigmaM(), UnanchoredSigmaM(), options_->odometry_z_sigma_m, tilt, tilt,
        UnanchoredSigmaRad() * kDegeneracyLengthM;
    const Matrix6d join = sigma.cwiseAbs2().asDiagonal();
    return join + MotionCovariance(Motion(odometry));
  }
  // The odometry's motion since the reference, or, with none yet, since the session's first scan.
  core::Pose Motion(const core::Pose& odometry) const {
    if (ref_ != nullptr) return ref_->odometry.Inverse() * odometry;
    if (session_->localised) return session_->localised_odometry.Inverse() * odometry;
    return session_->first_odometry.Inverse() * odometry;
  }
  // The acceptance gate of a scan at `odometry` (ScanRegistrarOptions::correction_gate_sigmas):
  // the σ of x, y together and of yaw from `predicted`, plus the lateral error the reference's
  // yaw σ and the odometry's yaw drift make over the distance driven (the covariances keep x, y
  // and yaw apart).
  void Gate(const Matrix6d& predicted, const core::Pose& odometry, double* gate_m,
            double* gate_rad) const {
    const double driven = Motion(odometry).translation.head<2>().norm();
    constexpr double kLeverSq = kDegeneracyLengthM * kDegeneracyLengthM;
    const double ref_yaw_var = ref_ != nullptr ? ref_->covariance(5, 5) / kLeverSq
                                               : UnanchoredSigmaRad() * UnanchoredSigmaRad();
    const double drift_yaw = options_->odometry_yaw_sigma_rad_per_m * driven;
    const double var_t = predicted(0, 0) + predicted(1, 1) + driven * driven * ref_yaw_var +
                         driven * driven * drift_yaw * drift_yaw / 3.0;
    const double var_yaw = predicted(5, 5) / (kDegeneracyLengthM * kDegeneracyLengthM);
    *gate_m = std::max(options_->min_correction_gate_m,
                       options_->correction_gate_sigmas * std::sqrt(std::max(var_t, 0.0)));
    *gate_rad = std::max(options_->min_correction_gate_rad,
                         options_->correction_gate_sigmas * std::sqrt(std::max(var_yaw, 0.0)));
  }
  // Selects the session of `context` and its reference scan for a scan at `odometry`.
  void Begin(const ScanContext& context, const core::Pose& odometry) {
    const Profile* profile = profiles_[static_cast<size_t>(context.profile)].get();
    if (profile != profile_) {  // its submap radius and matchers: the target is rebuilt
      profile_ = profile;
      options_ = &profile->options;
      target_valid_ = false;
      matchers_have_target_ = false;
    }
    session_ = &sessions_[context.session];
    if (!session_->started) {
      session_->started = true;
      session_->first_odometry = odometry;
      session_->own_frame = context.own_frame;
    }
    session_->last_scan = scans_added_;
    retry_ = context.retry;
    stamp_ns_ = context.stamp_ns;
    // A retry is re-anchored on the session's registered scan nearest in odometry, also before
    // the session has a live anchor: a session localised from its held scans registers them all
    // as retries, and with no reference each was guessed from the localisation alone — a camera
    // frame matched from there rather than placed by its laser scan, registered just before it
    // (the four SR4000 robots: r3's frames 50–64, 7–19 cm off, in two runs).
    ref_ = retry_ ? session_->Nearest(odometry) : session_->anchored ? &session_->anchor : nullptr;
  }
  int64_t scans_added() const { return scans_added_; }
  size_t local_map_voxels() const { return local_map_.voxel_count(); }

  // The fleet mask (other_robot_radius_m): the session's registered pose at the scan's stamp
  // into its track.
  void Track(const core::Pose& pose) {
    if (stamp_ns_ == 0) return;
    session_->newest_stamp_ns = std::max(session_->newest_stamp_ns, stamp_ns_);
    auto& track = session_->track;
    if (!track.empty() && track.back().first == stamp_ns_) {
      track.back().second = pose.translation.head<2>();  // the camera frame of its laser's stamp
    } else {
      track.emplace_back(stamp_ns_, pose.translation.head<2>());
    }
    // Kept for the scans registered long after they were taken (a held session's, once it is
    // localised; retries once the map grew), which see this robot where it was then.
    while (track.size() > kMaxTrack ||
           track.front().first < session_->newest_stamp_ns - kTrackKeepNs) {
      track.pop_front();
    }
  }
  // Where another session's robot may be at the scan's stamp, in the plane (map frame): within
  // `radius_m` of the segment a–b.
  struct OtherRobot {
    Eigen::Vector2d a;
    Eigen::Vector2d b;
    double radius_m;
  };
  // Where the other sessions' robots were at the scan's stamp (OtherRobotAt of each).
  std::vector<OtherRobot> OtherRobots() const {
    std::vector<OtherRobot> out;
    if (stamp_ns_ == 0 || !(options_->other_robot_radius_m > 0.0)) return out;
    // A session whose newest pose is older than the horizon has none to give (the sessions of
    // earlier days: OtherRobotAt's whole track is not walked for them).
    const int64_t horizon_ns = MaskHorizonNs();
    for (const auto& [name, session] : sessions_) {
      if (&session == session_ || session.newest_stamp_ns < stamp_ns_ - horizon_ns) continue;
      if (std::optional<OtherRobot> o = OtherRobotAt(session.track)) out.push_back(*o);
    }
    return out;
  }
  // How far in time from a scan's stamp another robot's poses still place it: the lag followed
  // (other_robot_max_lag_s), at least the nearest pose's other_robot_max_dt_s (ns).
  int64_t MaskHorizonNs() const {
    return static_cast<int64_t>(
        std::max(options_->other_robot_max_dt_s, options_->other_robot_max_lag_s) * 1e9);
  }
  // Where the robot of `track` was at the scan's stamp t. Between two of its tracked poses at
  // most other_robot_max_lag_s apart: the segment between them. After its newest (its upload
  // lags behind this one's: streams drift apart by a second and more), within
  // other_robot_max_lag_s: ahead of it at the speed of its last second (at most kMaxFleetSpeed),
  // the radius grown by a quarter of the distance for a turn or a stop. Otherwise its pose
  // nearest in time within other_robot_max_dt_s; none when there is none.
  std::optional<OtherRobot> OtherRobotAt(
      const std::deque<std::pair<int64_t, Eigen::Vector2d>>& track) const {
    const int64_t t = stamp_ns_;
    const auto ns = [](double s) { return static_cast<int64_t>(s * 1e9); };
    const int64_t max_dt = ns(options_->other_robot_max_dt_s);
    const int64_t max_lag = MaskHorizonNs();
    const std::pair<int64_t, Eigen::Vector2d>* before = nullptr;
    const std::pair<int64_t, Eigen::Vector2d>* after = nullptr;
    for (const auto& entry : track) {
      if (entry.first <= t && (before == nullptr || entry.first > before->first)) before = &entry;
      if (entry.first >= t && (after == nullptr || entry.first < after->first)) after = &entry;
    }
    const double r = options_->other_robot_radius_m;
    if (before != nullptr && after != nullptr && after->first - before->first <= max_lag) {
      return OtherRobot{before->second, after->second, r};
    }
    if (before != nullptr && after == nullptr && t - before->first <= max_lag) {
      // Its speed over its last second of track, from the newest pose at least 0.1 s older.
      const std::pair<int64_t, Eigen::Vector2d>* earlier = nullptr;
      for (const auto& entry : track) {
        const int64_t dt = before->first - entry.first;
        if (dt >= ns(0.1) && dt <= ns(1.0) &&
            (earlier == nullptr || entry.first > earlier->first)) {
          earlier = &entry;
        }
      }
      if (earlier != nullptr) {
        Eigen::Vector2d v = (before->second - earlier->second) /
                            (static_cast<double>(before->first - earlier->first) * 1e-9);
        if (v.norm() > kMaxFleetSpeed) v *= kMaxFleetSpeed / v.norm();
        const Eigen::Vector2d step = v * (static_cast<double>(t - before->first) * 1e-9);
        const Eigen::Vector2d ahead = before->second + step;
        return OtherRobot{ahead, ahead, r + 0.25 * step.norm()};
      }
    }
    const std::pair<int64_t, Eigen::Vector2d>* nearest = nullptr;
    if (before != nullptr && t - before->first <= max_dt) nearest = before;
    if (after != nullptr && after->first - t <= max_dt &&
        (nearest == nullptr || after->first - t < t - nearest->first)) {
      nearest = after;
    }
    if (nearest == nullptr) return std::nullopt;
    return OtherRobot{nearest->second, nearest->second, r};
  }
  // True when map point p (in the plane) lies on one of `others`.
  static bool OnOtherRobot(const Eigen::Vector2d& p, const std::vector<OtherRobot>& others) {
    return std::any_of(others.begin(), others.end(), [&](const OtherRobot& o) {
      const Eigen::Vector2d ab = o.b - o.a;
      const double len_sq = ab.squaredNorm();
      const double u = len_sq > 0.0 ? std::clamp((p - o.a).dot(ab) / len_sq, 0.0, 1.0) : 0.0;
      return (o.a + u * ab - p).squaredNorm() < o.radius_m * o.radius_m;
    });
  }
  // Leaves out the returns (base frame, the scan at planar `pose`) on other robots; how many.
  size_t LeaveOutOtherRobots(const Pose2& pose, std::vector<Eigen::Vector2d>* returns) const {
    const std::vector<OtherRobot> others = OtherRobots();
    if (others.empty()) return 0;
    const Eigen::Rotation2Dd r(pose.z());
    const size_t before = returns->size();
    returns->erase(std::remove_if(returns->begin(), returns->end(),
                                  [&](const Eigen::Vector2d& q) {
                                    return OnOtherRobot(r * q + pose.head<2>(), others);
                                  }),
                   returns->end());
    return before - returns->size();
  }
  // Leaves out the points (sensor frame, the sensor at `sensor`) on other robots; how many.
  size_t LeaveOutOtherRobots(const core::Pose& sensor, core::PointCloud* cloud) const {
    const std::vector<OtherRobot> others = OtherRobots();
    if (others.empty()) return 0;
    size_t kept = 0;
    for (size_t i = 0; i < cloud->points.size(); ++i) {
      const Eigen::Vector3d p = sensor * cloud->points[i].cast<double>();
      if (OnOtherRobot(p.head<2>(), others)) continue;
      cloud->points[kept] = cloud->points[i];
      if (cloud->has_intensity()) cloud->intensity[kept] = cloud->intensity[i];
      ++kept;
    }
    const size_t left_out = cloud->points.size() - kept;
    cloud->points.resize(kept);
    if (cloud->has_intensity()) cloud->intensity.resize(kept);
    return left_out;
  }

 private:
  // A scan's refusal: why, and the detail to report.
  struct Refusal {
    UnregisteredReason reason;
    std::string detail;
  };
  // The scan AddScan is adding: what its steps share until FinishScan.
  struct PendingScan {
    Clock::time_point start;
    core::Pose odometry;
    core::Pose extrinsic;
    core::PointCloud cloud;  // preprocessed (sensor frame)
    core::Pose guess_sensor;
    core::Pose pose_sensor;  // where the scan is inserted: the guess until it is registered
    Matrix6d predicted = Matrix6d::Zero();  // the guess's covariance
    // Recorded with the anchor when the scan is registered: the registration's posterior, the
    // laser scan's covariance when it places the scan, zero for the map's first scan.
    Matrix6d posterior_covariance = Matrix6d::Zero();
    bool manhattan = false;  // the Manhattan heading is in use for this scan
    // Relocate moved the guess to the global search's answer: what it found, for the detail
    // (empty when it did not).
    std::string relocation;
    ScanResult result;
  };
  // AddScan's steps, in order. The guess, its covariance and gate, the search window.
  void StartAtGuess(PendingScan* s);
  // The scan's outcome: its status; the scan inserted into the local map (when registered, or
  // with insert_unregistered) and, when registered, recorded as its session's anchor.
  ScanResult FinishScan(PendingScan* s, UnregisteredReason reason, std::string detail);
  // follow_planar_laser: placed by the session's last laser scan and the odometry since.
  ScanResult PlaceByLaser(PendingScan* s);
  // The map's first scan: it defines the map frame at its guess.
  ScanResult DefineMap(PendingScan* s);
  // A guess more uncertain than the widest correlative search (relocate_beyond_window): the
  // global search within the gate; a unique answer becomes the guess (s->relocation), else the
  // refusal.
  std::optional<Refusal> Relocate(PendingScan* s);
  // The guess moved to `map_base` (the plane pose of a global search's answer; the guess keeps its
  // height and tilt), as uncertain as a localisation: its covariance, gate and search window.
  void MoveGuess(PendingScan* s, const PlanarPose& map_base);
  // The registration: the target around the guess, the registration points (their wall normals
  // into `walls` with the Manhattan heading), Register. A refusal when the submap or the
  // registration points are too few.
  std::optional<Refusal> MatchScan(PendingScan* s, std::vector<Eigen::Vector3f>* walls,
                                   core::Pose* corrected_sensor);
  // The registered pose `corrected_sensor` through the acceptance gates: refused, or accepted
  // (levelled with planar_odometry, fixing the Manhattan axes from `walls`).
  ScanResult JudgeMatch(PendingScan* s, const std::vector<Eigen::Vector3f>& walls,
                        core::Pose corrected_sensor);
  // The gates, in order: not converged, another basin scoring nearly as well where the odometry
  // leaves more room than the default window, poor fitness, beyond the hard bounds, seeing
  // through the map (its ratio into `result` and `figures`).
  std::optional<Refusal> CheckAcceptance(const core::Pose& corrected_sensor, std::string* figures,
                                         ScanResult* result) const;
  // A correction beyond the odometry's gate, or any answer to a guess more uncertain than the
  // search window (verify_uncertain; `why` says which), stop-and-scan: refused without
  // verify_starts; accepted when the matcher converges to it from the starts around it (OneBasin)
  // or, when most starts agree on another pose, that pose in turn (AcceptMajority); else ambiguous.
  // Appends the verdicts to `figures`.
  std::optional<Refusal> VerifyBeyondGate(PendingScan* s, core::Pose* corrected_sensor,
                                          core::Pose* corrected, std::string* figures,
                                          const char* why);
  // Most starts agree on another pose `majority` (sensor): the second hypothesis, verified in
  // turn (its own starts, its fitness in AlignFrom, its free space, the hard bounds). Whether
  // it is one basin; it then replaces the correction (`corrected_sensor`, the base pose
  // `corrected`, the result's correction and see-through figures).
  bool AcceptMajority(PendingScan* s, const Eigen::Matrix4f& majority, core::Pose* corrected_sensor,
                      core::Pose* corrected, std::string* figures);

  // The planar-laser scan AddPlanarLaserScan is adding: what its steps share.
  struct PendingLaserScan {
    Clock::time_point start;
    core::Pose odometry;
    std::vector<Eigen::Vector2d> returns;    // base frame, in the scan plane
    Matrix6d covariance = Matrix6d::Zero();  // of the pose, when registered
    bool placed_at_guess = false;            // registered where it was guessed, not matched
    double plane_z = 0.0;                    // map-frame height of the scan plane (at the guess)
    ScanResult result;
  };
  // A jump of the odometry (a wheel slip, a bump on a threshold) under a live laser scan that
  // explains `inlier_ratio` of its returns: the session's last laser scan matched against the map
  // (Session::laser_sight) explained at least kSightInliers, within kJumpWindowM of odometry
  // before — or at any distance while the session is lost (Session::laser_lost: no laser scan
  // registered since the last sudden loss) — and this scan, which found enough of the laser map
  // to iterate on (`iterations` > 0), explains less than half as much. While lost, a scan is
  // taken again only where it explains as much as the robot's scans did before the jump: after a
  // jump along a corridor, one scan in a stretch of refusals matched the corridor's other part
  // with inliers 0.3 and the robot went on there, 0.49 m off. (With no iteration the laser map is
  // not there to lose: a young map whose first scan's returns are not confirmed yet, another
  // robot's edge.) Scans a tenth of a second apart see the same walls; a robot driving onto new
  // ground loses them over many scans, not at once. Without it, a jump of 0.5 m or 0.15 rad on the
  // lab's SR4000 route extended the laser map at the wrong guess (a second copy of the walls, every
  // frame placed there) and 0.6 m along the corridor was taken 0.39 m off with inliers 0.305
  // (OwnFrameTest.*JumpOfTheOdometry*).
  bool SuddenLoss(const core::Pose& odometry, int iterations, double inlier_ratio) const {
    constexpr double kSightInliers = 0.6;
    constexpr double kJumpWindowM = 1.0;
    const std::optional<Session::LaserSight>& sight = session_->laser_sight;
    if (retry_ || iterations == 0 || !sight.has_value() || sight->inlier_ratio < kSightInliers) {
      return false;
    }
    const double moved = (odometry.translation - sight->odometry.translation).head<2>().norm();
    return (session_->laser_lost || moved <= kJumpWindowM) &&
           inlier_ratio < 0.5 * sight->inlier_ratio;
  }
  // AddPlanarLaserScan's steps. The outcome: its status; when registered at `pose`, the returns
  // inserted into the laser map and the scan recorded as its session's (laser) anchor.
  ScanResult FinishLaserScan(PendingLaserScan* s, UnregisteredReason reason, std::string detail,
                             const Pose2& pose);
  // Placed at `guess` without a match, with `covariance` (zero for the laser map's first scan,
  // which defines the map): no correction, the match's figures (if any) only reported.
  ScanResult PlaceAtLaserGuess(PendingLaserScan* s, const Pose2& guess, const Matrix6d& covariance,
                               std::string detail);
  // Matched against the laser map from `guess`, through the laser's acceptance gates.
  ScanResult MatchLaserScan(PendingLaserScan* s, const Pose2& guess);
  // A 3D frame whose laser scan of the same spot (Session::laser_refused), guessed the same way,
  // was refused: it converged beyond its bounds, lost the map at once (SuddenLoss), or found too
  // little of it. The laser holds the pose better than the camera does; a 3D frame matched from a
  // guess the laser could not confirm finds a wrong basin as readily as the right one — the mixed
  // fleet with people: a ToF camera's frames 1.8 m off for 11 s, each fitting its neighbours to
  // 3.5–3.9 cm, while every laser scan beside them was refused (1.5 m, then not converged); a
  // jump of the odometry 0.6 m along a corridor: frames taken 0.6 m off with NDT inliers 0.96.
  // Refused like the laser scan, and retried with it. (Not when the laser had too few returns:
  // the camera alone then.)
  ScanResult RefuseWithItsLaserScan(PendingScan* s) {
    return FinishScan(s, session_->laser_refused->reason,
                      absl::StrCat("the planar laser scan of its spot was refused (",
                                   session_->laser_refused->detail,
                                   "): the frame is not matched from the same guess"));
  }
  // Refused (kPoorFitness) by SuddenLoss, with `figures` and why.
  ScanResult RefuseSuddenLoss(PendingLaserScan* s, std::string figures, const Pose2& guess);
  // A laser scan that finds no laser map to match — the laser map begins with it, or it sees too
  // little of it — where 3D scans mapped: its returns matched against the 3D map's structure in
  // its scan plane (StructureSlice), so that the laser map begins, or grows, in the 3D map's frame
  // rather than at the guess's error. Registered when that match converges with min_inlier_ratio
  // and a correction within the laser's bounds; nullopt otherwise (the caller goes on as without).
  std::optional<ScanResult> MatchLaserToStructure(PendingLaserScan* s, const Pose2& guess,
                                                  const char* why);
  // The local map's voxels within planar_laser.match_radius_m of `centre` and within
  // kSliceHalfHeightM (at least a leaf) of height `plane_z`, in the plane (map frame).
  std::vector<Eigen::Vector2d> StructureSlice(const Eigen::Vector2d& centre, double plane_z) const;
  // A scan that sees little or none of the laser map (PlanarLaserOptions::extend_where_unmapped):
  // placed at `guess`, with the guess's covariance, when its session's guess is one the laser
  // can build on; else refused for `refusal`.
  ScanResult ExtendOrRefuseLaserScan(PendingLaserScan* s, const Pose2& guess,
                                     UnregisteredReason refusal, std::string figures);

  // Rebuilds the matchers' target around `sensor` when it is stale. Returns false when the
  // local map has nothing near it.
  // `scan`: the preprocessed scan (sensor frame), for the view cone.
  bool EnsureTarget(const core::Pose& sensor, const core::PointCloud& scan, double* ms);
  void SetMatcherTargets() {
    profile_->matcher->SetTarget(target_, target_fitted_normals_);
    if (profile_->coarse != nullptr) profile_->coarse->SetTarget(target_, target_fitted_normals_);
    matchers_have_target_ = true;
  }
  // `walls`: the sensor-frame wall normals of `source_sensor` for the Manhattan heading (empty
  // when it is off).
  // `predicted`: the guess's covariance; `posterior_covariance` receives the result's.
  // `dense_sensor`: every registration voxel `source_sensor` was drawn from, for the polish.
  void Register(const core::PointCloud& source_sensor, const core::PointCloud& dense_sensor,
                const core::Pose& guess_sensor, const core::Pose& motion,
                const std::vector<Eigen::Vector3f>& walls, const Matrix6d& predicted,
                core::Pose* corrected_sensor, Matrix6d* posterior_covariance, ScanResult* result);
  // Register's last step: the profile's polisher from the converged `match` over `dense_sensor`
  // (the part of it the correlative grid knows from `start`, as for the source); its answer
  // replaces the match's when it converges and moves the sensor at most polish_correspondence_m.
  void Polish(const core::PointCloud& dense_sensor, const Eigen::Matrix4f& start,
              internal::MatchResult* match, ScanResult* result);
  // Register's steps. The coarse stage and the method from `start` (`fine_only`: neither, the
  // start as it is); sets result->converged and result->iterations.
  internal::MatchResult LocalMatch(const internal::PclCloud::Ptr& source, Eigen::Matrix4f start,
                                   bool fine_only, ScanResult* result);
  // The fine stage of a converged `match`: RefineWithOdometryPrior (with its posterior into
  // `posterior_covariance`) or the refine stage, when on; adds its iterations to `result`.
  void RefineMatch(const internal::PclCloud::Ptr& source, const std::vector<Eigen::Vector3f>& walls,
                   const core::Pose& guess_sensor, const Matrix6d& predicted,
                   internal::MatchResult* match, Matrix6d* posterior_covariance,
                   ScanResult* result);
  // The posterior covariance of `source` registered at `result` from the guess at `center`
  // whose covariance is `predicted` (without the odometry prior).
  Matrix6d FusedCovariance(const internal::PclCloud& source, const Eigen::Matrix4f& result,
                           const Eigen::Vector3d& center, const Matrix6d& predicted) const;
  void Insert(const core::PointCloud& map_points, const core::Pose& sensor);
  // The part of `source` that lands in space the map has seen when placed by `pose` (all of it
  // when too little would be left): points beyond the map's reach would pull the local matchers
  // back onto the known part, the bias that makes them slide along corridors.
  internal::PclCloud::Ptr KnownOverlap(const internal::PclCloud::Ptr& source,
                                       const Eigen::Matrix4f& pose) const;
  // The guess moved by the correlative search's winner (unchanged when the search has nothing
  // to work with).
  Eigen::Matrix4f CorrelativeStart(const internal::PclCloud& source, const Eigen::Matrix4f& guess,
                                   ScanResult* result);
  // Point-to-plane information H = Σ J Jᵀ of `source` placed by `result` (see below), over the
  // `*rows` points paired with a planar map point.
  Eigen::Matrix<double, 6, 6> Information(const internal::PclCloud& source,
                                          const Eigen::Matrix4f& result,
                                          const Eigen::Vector3d& center, int* rows) const;
  Eigen::Matrix4f ProjectOutDegenerate(const internal::PclCloud& source,
                                       const Eigen::Matrix4f& guess, const Eigen::Matrix4f& result,
                                       int* degenerate);
  // The fine stage with the odometry prior (options_->odometry_prior): Gauss-Newton on the
  // point-to-plane residuals of `source` from `start`, plus the odometry's information on the
  // correction from `guess`; `motion`: the odometry's motion since the last registered scan;
  // with the Manhattan axes fixed, the heading residual of `walls` (see Register).
  internal::MatchResult RefineWithOdometryPrior(const internal::PclCloud& source,
                                                const std::vector<Eigen::Vector3f>& walls,
                                                const Eigen::Matrix4f& guess,
                                                const Eigen::Matrix4f& start,
                                                const Matrix6d& prior_information,
                                                Matrix6d* posterior_covariance) const;
  // RefineWithOdometryPrior's steps. One Gauss-Newton step's point-to-plane system of `source`
  // placed by `transform` (the pairs within the target's surface): H and g added to `h`, `g`;
  // returns the pairs.
  int PointToPlaneSystem(const internal::PclCloud& source, const Eigen::Matrix4f& transform,
                         Matrix6d* h, Vector6d* g) const;
  // With the Manhattan axes fixed: the heading residual of `walls` placed by `transform`, added
  // to `h`, `g` when the walls agree on an offset within manhattan_max_offset_rad.
  void AddManhattanHeading(const std::vector<Eigen::Vector3f>& walls,
                           const Eigen::Matrix4f& transform, Matrix6d* h, Vector6d* g) const;
  // Covariance of the odometry's motion since the anchor, in correction coordinates.
  Matrix6d MotionCovariance(const core::Pose& motion) const;
  // Manhattan heading: fixes the axes from the first scan whose walls agree on them (its
  // sensor-frame wall normals `walls`, placed by `pose`); no-op once fixed or when off.
  void MaybeFixManhattanAxes(const std::vector<Eigen::Vector3f>& walls, const core::Pose& pose);

  // The sensor profiles (Create's options, then its others) and the one of the scan being added
  // (ScanContext::profile); options_ is its options.
  std::vector<std::unique_ptr<Profile>> profiles_;
  const Profile* profile_ = nullptr;
  const ScanRegistrarOptions* options_ = nullptr;
  LocalMap local_map_;
  // Per target point: whether its surface continues on all four sides along its plane (a cell
  // of edge submap_leaf_m occupied kInteriorLeaves leaves away); false where not planar.
  // Computed once per target, when odometry_prior is on.
  std::vector<char> InteriorFlags() const;
  static constexpr double kInteriorLeaves = 1.5;

  // Manhattan heading: the map-frame yaw of the wall axes (mod 90°), once a scan fixed them.
  bool manhattan_fixed_ = false;
  double manhattan_axis_rad_ = 0.0;

  PointIndex target_index_;  // over target_: the fine stage's pairs, the fitness
  std::vector<Eigen::Vector3f> target_normals_;         // per target point; zero when not planar
  std::vector<Eigen::Vector3f> target_fitted_normals_;  // per target point: the ICP's normals
  internal::PclCloud::Ptr target_;
  std::unique_ptr<CorrelativeGrid> correlative_grid_;  // when correlative_search is on
  // Per target point, when odometry_prior is on: inside the observed surface, not on its edge.
  std::vector<char> target_interior_;

  bool has_map_ = false;
  bool target_valid_ = false;
  bool matchers_have_target_ = false;  // the profile's matcher and coarse hold target_
  core::Pose target_center_;           // sensor pose the target was built around
  int scans_since_target_ = 0;
  // A registered scan a session's guesses are re-anchored on.
  struct Anchor {
    core::Pose pose;      // corrected map ← base
    core::Pose odometry;  // its odometry pose
    // odometry_prior: covariance of the pose's correction (zero for the map's first scan);
    // otherwise the registration's posterior ((H / σ² + predicted⁻¹)⁻¹). With planar_odometry
    // its z, roll and pitch stay zero (they are absolute).
    Matrix6d covariance = Matrix6d::Zero();
    bool from_laser = false;  // a planar-laser scan
  };
  // Two odometry poses of one spot: a frame's laser scan and its 3D scan (kSameSpotM / _Rad).
  static bool SameSpot(const core::Pose& a, const core::Pose& b) {
    constexpr double kSameSpotM = 0.05;
    constexpr double kSameSpotRad = 0.02;
    return (a.translation - b.translation).norm() <= kSameSpotM &&
           std::abs(core::WrapAngle(YawOf(a.rotation) - YawOf(b.rotation))) <= kSameSpotRad;
  }
  // Every robot session's own anchoring: its odometry is its own frame's.
  struct Session {
    bool anchored = false;
    Anchor anchor;  // the last registered scan in upload order
    // Registered scans, oldest first (at most kMaxSessionHistory): the references of retries.
    std::deque<Anchor> registered;
    // The anchor is a registered planar-laser scan (with follow_planar_laser: the next scans
    // are placed, not matched); its quality figures, reported with the scans it places.
    bool anchor_from_laser = false;
    double laser_fitness_rmse_m = 0.0;
    double laser_inlier_ratio = 0.0;
    bool laser_placed_at_guess = false;  // the anchor's laser scan was placed, not matched
    // The session's last laser scan (live or retried), when it was refused for another reason than
    // too few returns: its odometry, reason and figures. Reset when one is registered.
    struct LaserRefusal {
      core::Pose odometry;
      UnregisteredReason reason;
      std::string detail;
    };
    std::optional<LaserRefusal> laser_refused;
    // The last live laser scan matched against the map and registered: its odometry, inliers.
    struct LaserSight {
      core::Pose odometry;
      double inlier_ratio = 0.0;
    };
    std::optional<LaserSight> laser_sight;
    bool laser_lost = false;  // a live laser scan was refused by SuddenLoss, none registered since
    // Where its scans were registered, in the plane, by time stamp (kTrackKeepNs, kMaxTrack; newest
    // last): where the others' scans see this robot (other_robot_radius_m).
    std::deque<std::pair<int64_t, Eigen::Vector2d>> track;
    int64_t newest_stamp_ns = 0;  // of its track, ever
    int64_t last_scan = 0;        // scans_added_ when the session last added a scan
    bool started = false;         // it added a scan
    core::Pose first_odometry;    // the odometry of its first scan
    // ScanContext::own_frame: until `localised`, its scans are held and their structure is the
    // evidence of a global search; then map ← odom is `map_from_odom`, found at the odometry
    // `localised_odometry`.
    bool own_frame = false;
    bool localised = false;
    core::Pose map_from_odom;
    core::Pose localised_odometry;
    std::shared_ptr<HeldEvidence> evidence;
    // `live`: in upload order (the anchor moves on); a retry only adds a reference.
    void Record(const Anchor& a, bool live) {
      if (live) {
        anchor = a;
        anchored = true;
      }
      registered.push_back(a);
      if (registered.size() > kMaxSessionHistory) registered.pop_front();
    }
    // The registered scan whose odometry position is nearest `odometry`'s (the live anchor too,
    // once there is one); null when the session has none.
    const Anchor* Nearest(const core::Pose& odometry) const {
      const Anchor* best = anchored ? &anchor : nullptr;
      double best_d = anchored ? (anchor.odometry.translation - odometry.translation).norm()
                               : std::numeric_limits<double>::infinity();
      for (const Anchor& a : registered) {
        const double d = (a.odometry.translation - odometry.translation).norm();
        if (d < best_d) {
          best_d = d;
          best = &a;
        }
      }
      return best;
    }
  };
  static constexpr size_t kMaxSessionHistory = 8192;
  // Session::track: the last 10 min of poses, at most 12 000 (20 min of a 10 Hz robot).
  static constexpr int64_t kTrackKeepNs = 600'000'000'000;
  static constexpr size_t kMaxTrack = 12'000;
  // The fastest a fleet's robot is taken to drive where its pose is extrapolated (OtherRobotAt;
  // m/s): a pose wrongly registered does not turn into a mask metres long.
  static constexpr double kMaxFleetSpeed = 2.0;
  // A session that added no scan in this many scans of the map no longer keeps its part of the
  // local map from eviction.
  static constexpr int64_t kActiveSessionScans = 2000;
  // Local-map blocks are kept near the latest pose of every active session.
  void Evict(const Eigen::Vector3d& latest);
  // The matcher from `start` (coarse stage, the method, the refine stage when on): the
  // transform, and whether it converged with acceptable fitness.
  // Inlier ratio and inlier RMSE of `source` placed by `pose` (fitness_inlier_m); false when no
  // point has a map point that close.
  bool Fitness(const internal::PclCloud& source, const Eigen::Matrix4f& pose, double* inlier_ratio,
               double* rmse_m) const;
  bool AlignFrom(const internal::PclCloud::Ptr& source, const Eigen::Matrix4f& start,
                 Eigen::Matrix4f* out, double* inlier_ratio = nullptr);
  // A correction beyond the gate: whether the matcher converges to `answer` from every start of
  // verify_starts spread around it (and from `guess`) that converges with acceptable fitness.
  // `detail` says how many agreed and the farthest disagreement.
  // When it does not, `*majority` (when not null) receives the pose most of the converged starts
  // agree on (more than half of all starts, within verify_agree_*), if there is one: a second
  // hypothesis for the caller to verify in turn.
  bool OneBasin(const Eigen::Matrix4f& guess, const Eigen::Matrix4f& answer, double gate_rad,
                std::string* detail, std::optional<Eigen::Matrix4f>* majority = nullptr);
  // Of the verification's starts that converged elsewhere than the answer (`elsewhere`), the
  // first that more than half of all `starts` agree on (within verify_agree_*), if any.
  std::optional<Eigen::Matrix4f> MajorityOf(const std::vector<Eigen::Matrix4f>& elsewhere,
                                            size_t starts) const;
  // The share of up to see_through_rays rays (sensor → registration point of `source` placed by
  // `pose`) that pass through a planar map point of the target (ScanRegistrarOptions).
  double SeeThroughRatio(const internal::PclCloud& source, const Eigen::Matrix4f& pose) const;
  // icp_hypothesis: point-to-plane ICP (and the refine stage) from `start`; replaces `match`
  // (returns true) when it converges explaining more registration points.
  bool SecondHypothesis(const internal::PclCloud::Ptr& source, const Eigen::Matrix4f& start,
                        internal::MatchResult* match);
  // ScanResult::plane_tight_share and plane_residual_m of `source` placed by `pose`.
  void PlaneEvidence(const internal::PclCloud& source, const Eigen::Matrix4f& pose,
                     ScanResult* result) const;
  std::map<std::string, Session> sessions_;
  Session* session_ = nullptr;   // of the scan being added
  const Anchor* ref_ = nullptr;  // its reference; null: the session has none yet
  bool retry_ = false;
  int64_t stamp_ns_ = 0;  // ScanContext::stamp_ns of the scan being added
  float floor_z_ = 0.0f;  // map-frame height of the scan's base (the correlative band's floor)
  CorrelativeSearchOptions search_;      // of the scan being added: the window follows its gate
  internal::PclCloud::Ptr last_source_;  // the registration points of the last Register
  int64_t scans_added_ = 0;
  PlanarLaserMap laser_map_{options_->planar_laser};
  // The whole map's plane footprint, where own-frame sessions are localised.
  MapFootprint footprint_{options_->localiser};
  std::string localised_detail_;  // of the scan that localised its session, for its detail

 public:
  // ScanContext::own_frame: whether the scan at `odometry` (odom ← base), whose structure in the
  // session's odometry frame is `odom_structure`, waits for its session to be localised. False
  // when the session is anchored or localised — now, by this scan (result->localised), or because
  // it meets an empty map, whose frame its odometry's becomes. True: *result is the held result.
  bool HoldUnlocalised(const std::vector<Eigen::Vector2f>& odom_structure,
                       const core::Pose& odometry, ScanResult* result);
  // The session is placed: map ← odom is `map_from_odom`, found at its odometry `odometry`; its
  // evidence is dropped.
  static void Localise(Session* session, const core::Pose& map_from_odom,
                       const core::Pose& odometry) {
    session->localised = true;
    session->map_from_odom = map_from_odom;
    session->localised_odometry = odometry;
    session->evidence.reset();
  }
  // A registered scan's points (map frame, its base at height base_z) into the footprint.
  void AddToFootprint(const std::vector<Eigen::Vector3f>& map_points, double base_z);
  // Laser returns (base frame) of a scan at planar pose `pose` into the footprint.
  void AddLaserToFootprint(const std::vector<Eigen::Vector2d>& returns, const Pose2& pose);
  std::string TakeLocalisedDetail() { return std::exchange(localised_detail_, {}); }
  std::vector<ScanRegistrar::Relocalised> RelocaliseHeldSessions();
  bool relocalising() const {
    for (const auto& [name, session] : sessions_) {
      if (session.evidence != nullptr && session.evidence->replaying()) return true;
    }
    return false;
  }
};

std::vector<ScanRegistrar::Relocalised> ScanRegistrar::Impl::RelocaliseHeldSessions() {
  std::vector<ScanRegistrar::Relocalised> out;
  for (auto& [name, session] : sessions_) {
    if (!session.own_frame || session.anchored || session.localised || !session.evidence) {
      continue;
    }
    std::optional<HeldEvidence::Replayed> replayed = session.evidence->ReplayStep(footprint_);
    if (!replayed || !replayed->attempt.localised) continue;
    Localise(&session, replayed->attempt.map_from_odom, replayed->odometry);
    out.push_back({name, replayed->held_index,
                   absl::StrCat("its held scans searched again: ", replayed->attempt.detail)});
  }
  return out;
}

bool ScanRegistrar::Impl::HoldUnlocalised(const std::vector<Eigen::Vector2f>& odom_structure,
                                          const core::Pose& odometry, ScanResult* result) {
  Session& session = *session_;
  if (!session.own_frame || session.anchored || session.localised) return false;
  if (footprint_.empty() && !has_map_ && laser_map_.empty()) {
    // The map's first session: its odometry frame is the map frame.
    Localise(&session, core::Pose::Identity(), odometry);
    result->localised = true;
    localised_detail_ = "the map was empty: the session's odometry frame is the map frame";
    return false;
  }
  if (session.evidence == nullptr) {
    session.evidence = std::make_shared<HeldEvidence>(options_->localiser);
  }
  session.evidence->Add(odom_structure, odometry);
  const LocaliseAttempt attempt = session.evidence->TryLocalise(footprint_);
  if (attempt.searched) {
    result->localise_score = attempt.match.score;
    result->localise_runner_up_score = attempt.match.runner_up_score;
  }
  if (!attempt.localised) {
    result->status = ScanStatus::kHeld;
    result->guess = odometry;
    result->pose = odometry;
    result->detail = absl::StrCat(
        "session not localised in the map yet (its odometry frame is its own): ", attempt.detail);
    return true;
  }
  Localise(&session, attempt.map_from_odom, odometry);
  result->localised = true;
  localised_detail_ = attempt.detail;
  return false;
}

void ScanRegistrar::Impl::AddToFootprint(const std::vector<Eigen::Vector3f>& map_points,
                                         double base_z) {
  footprint_.AddStructure(StructureBand(map_points, base_z, options_->localiser));
  std::vector<Eigen::Vector2f> seen;
  seen.reserve(map_points.size());
  for (const Eigen::Vector3f& p : map_points) seen.push_back(p.head<2>());
  footprint_.AddSeen(seen);
}

void ScanRegistrar::Impl::AddLaserToFootprint(const std::vector<Eigen::Vector2d>& returns,
                                              const Pose2& pose) {
  const Eigen::Rotation2Dd r(pose.z());
  std::vector<Eigen::Vector2f> points;
  points.reserve(returns.size());
  for (const Eigen::Vector2d& q : returns) points.push_back((r * q + pose.head<2>()).cast<float>());
  footprint_.AddStructure(points);
}

bool ScanRegistrar::Impl::EnsureTarget(const core::Pose& sensor, const core::PointCloud& scan,
                                       double* ms) {
  const bool stale =
      !target_valid_ || scans_since_target_ >= options_->submap_rebuild_every_scans ||
      (sensor.translation - target_center_.translation).norm() >
          options_->submap_rebuild_distance_m ||
      (scans_since_target_ > 0 && RotationAngleRad(sensor.rotation, target_center_.rotation) >
                                      options_->submap_rebuild_angle_rad);
  if (!stale) return true;
  const Clock::time_point start = Clock::now();
  std::vector<Eigen::Vector3f> views;
  core::PointCloud around =
      local_map_.Extract(sensor.translation, options_->submap_radius_m, &views);
  if (options_->submap_view_cone) {
    KeepInCone(ViewConeOf(scan), sensor, options_->submap_rebuild_angle_rad,
               options_->submap_rebuild_distance_m, &around, &views);
  }
  // The ICP's target normals only when PCL's point-to-plane ICP (the method or the refine stage)
  // will use them: with the odometry prior and NDT they would be computed for nothing.
  const bool icp_normals =
      options_->method == RegistrationMethod::kPointToPlaneIcp || profile_->refiner != nullptr;
  if (!icp_normals) target_fitted_normals_.clear();
  const core::PointCloud submap =
      CullBackFaces(around, views, sensor.translation,
                    static_cast<size_t>(internal::IcpParams().normal_neighbours), options_->threads,
                    &target_normals_, icp_normals ? &target_fitted_normals_ : nullptr);
  target_valid_ = false;
  if (submap.size() < static_cast<size_t>(options_->min_scan_points)) {
    *ms += MsSince(start);
    return false;
  }
  target_ = internal::ToPcl(submap);
  // With the odometry prior most scans use the fine stage alone: the matchers' own structures
  // (NDT cells, ICP normals) are then built when first needed.
  matchers_have_target_ = false;
  if (!options_->odometry_prior) SetMatcherTargets();
  if (profile_->refiner != nullptr) profile_->refiner->SetTarget(target_, target_fitted_normals_);
  if (profile_->alternative != nullptr)
    profile_->alternative->SetTarget(target_, target_fitted_normals_);
  if (profile_->polisher != nullptr) profile_->polisher->SetTarget(target_, target_fitted_normals_);
  target_index_.Build(&target_->front().x, target_->size(), sizeof(pcl::PointXYZ));
  if (options_->odometry_prior) target_interior_ = InteriorFlags();
  if (options_->correlative_search) {
    std::vector<Eigen::Vector2f> seen;
    seen.reserve(submap.size());
    for (const Eigen::Vector3f& p : submap.points) seen.push_back(p.head<2>());
    const float floor_z = floor_z_;
    correlative_grid_ = std::make_unique<CorrelativeGrid>(
        HeightBand(submap.points, floor_z + static_cast<float>(options_->correlative_min_height_m),
                   floor_z + static_cast<float>(options_->correlative_max_height_m)),
        seen, options_->correlative);
  }
  target_valid_ = true;
  target_center_ = sensor;
  scans_since_target_ = 0;
  *ms += MsSince(start);
  return true;
}

void ScanRegistrar::Impl::Register(const core::PointCloud& source_sensor,
                                   const core::PointCloud& dense_sensor,
                                   const core::Pose& guess_sensor, const core::Pose& motion,
                                   const std::vector<Eigen::Vector3f>& walls,
                                   const Matrix6d& predicted, core::Pose* corrected_sensor,
                                   Matrix6d* posterior_covariance, ScanResult* result) {
  *posterior_covariance = predicted;
  internal::PclCloud::Ptr source = internal::ToPcl(source_sensor);
  Eigen::Matrix4f start = ToMatrix(guess_sensor);
  if (options_->correlative_search) {
    start = CorrelativeStart(*source, start, result);
    source = KnownOverlap(source, start);
  }
  const bool fine_only =
      options_->odometry_prior && ref_ != nullptr &&
      motion.translation.norm() < options_->matcher_min_motion_m &&
      Eigen::AngleAxisd(motion.rotation).angle() < options_->matcher_min_turn_rad;
  internal::MatchResult match = LocalMatch(source, start, fine_only, result);
  if (match.converged) {
    RefineMatch(source, walls, guess_sensor, predicted, &match, posterior_covariance, result);
  }
  if (profile_->alternative != nullptr && SecondHypothesis(source, start, &match)) {
    result->converged = true;
    result->iterations += match.iterations;
    result->icp_hypothesis = true;
  }
  if (profile_->polisher != nullptr && match.converged) Polish(dense_sensor, start, &match, result);
  if (options_->degeneracy_min_eigen_ratio > 0.0 && !options_->odometry_prior) {
    match.transform = ProjectOutDegenerate(*source, ToMatrix(guess_sensor), match.transform,
                                           &result->degenerate_directions);
  }
  *corrected_sensor = FromMatrix(match.transform);

  const Eigen::Matrix4f t = match.transform;
  Fitness(*source, t, &result->inlier_ratio, &result->fitness_rmse_m);
  if (!options_->odometry_prior && match.converged) {
    *posterior_covariance = FusedCovariance(*source, t, guess_sensor.translation, predicted);
  }
  if (!options_->odometry_prior) PlaneEvidence(*source, t, result);  // not on the 30 Hz path
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> horizontal(
      posterior_covariance->block<2, 2>(0, 0));
  result->posterior_sigma_m = std::sqrt(std::max(horizontal.eigenvalues()(1), 0.0));
  result->posterior_sigma_rad =
      std::sqrt(std::max((*posterior_covariance)(5, 5), 0.0)) / kDegeneracyLengthM;
  last_source_ = source;
}

void ScanRegistrar::Impl::Polish(const core::PointCloud& dense_sensor, const Eigen::Matrix4f& start,
                                 internal::MatchResult* match, ScanResult* result) {
  const internal::MatchResult fine = profile_->polisher->Align(
      KnownOverlap(internal::ToPcl(dense_sensor), start), match->transform);
  result->iterations += fine.iterations;
  if (!fine.converged) return;
  const Eigen::Vector3f moved =
      fine.transform.block<3, 1>(0, 3) - match->transform.block<3, 1>(0, 3);
  if (moved.norm() > options_->polish_correspondence_m) return;  // not a polish: keep the answer
  match->transform = fine.transform;
}

void ScanRegistrar::Impl::PlaneEvidence(const internal::PclCloud& source,
                                        const Eigen::Matrix4f& pose, ScanResult* result) const {
  const float max_sq = static_cast<float>(options_->fitness_inlier_m * options_->fitness_inlier_m);
  std::vector<float> residuals;
  residuals.reserve(source.size());
  size_t index = 0;
  float distance_sq = 0.0f;
  for (const pcl::PointXYZ& p : source) {
    const Eigen::Vector3f q = (pose * Eigen::Vector4f(p.x, p.y, p.z, 1.0f)).head<3>();
    if (!target_index_.Nearest(q, max_sq, &index, &distance_sq)) continue;
    const Eigen::Vector3f& n = target_normals_[index];
    if (n.squaredNorm() < 0.5f) continue;
    residuals.push_back(std::abs(n.dot(q - target_index_.point(index))));
  }
  if (residuals.empty()) return;
  const auto tight = std::count_if(residuals.begin(), residuals.end(), [](float r) {
    return r <= static_cast<float>(kTightPlaneResidualM);
  });
  result->plane_tight_share = static_cast<double>(tight) / static_cast<double>(residuals.size());
  const auto middle = residuals.begin() + static_cast<std::ptrdiff_t>(residuals.size() / 2);
  std::nth_element(residuals.begin(), middle, residuals.end());
  result->plane_residual_m = *middle;
}

internal::MatchResult ScanRegistrar::Impl::LocalMatch(const internal::PclCloud::Ptr& source,
                                                      Eigen::Matrix4f start, bool fine_only,
                                                      ScanResult* result) {
  if (!fine_only && !matchers_have_target_) SetMatcherTargets();  // deferred by EnsureTarget
  int coarse_iterations = 0;
  if (profile_->coarse != nullptr && !fine_only) {
    const internal::MatchResult coarse = profile_->coarse->Align(source, start);
    coarse_iterations = coarse.iterations;
    if (coarse.converged) start = coarse.transform;
  }
  internal::MatchResult match;
  if (fine_only) {
    match.transform = start;
    match.converged = true;
  } else {
    match = profile_->matcher->Align(source, start);
  }
  result->converged = match.converged;
  result->iterations = coarse_iterations + match.iterations;
  return match;
}

bool ScanRegistrar::Impl::SecondHypothesis(const internal::PclCloud::Ptr& source,
                                           const Eigen::Matrix4f& start,
                                           internal::MatchResult* match) {
  internal::MatchResult other = profile_->alternative->Align(source, start);
  if (!other.converged) return false;
  if (profile_->refiner != nullptr) {
    const internal::MatchResult fine = profile_->refiner->Align(source, other.transform);
    if (fine.converged) other.transform = fine.transform;
  }
  double other_ratio = 0.0;
  double other_rmse = 0.0;
  Fitness(*source, other.transform, &other_ratio, &other_rmse);
  double ratio = 0.0;
  double rmse = 0.0;
  if (match->converged) Fitness(*source, match->transform, &ratio, &rmse);
  if (other_ratio <= ratio) return false;
  *match = other;
  return true;
}

void ScanRegistrar::Impl::RefineMatch(const internal::PclCloud::Ptr& source,
                                      const std::vector<Eigen::Vector3f>& walls,
                                      const core::Pose& guess_sensor, const Matrix6d& predicted,
                                      internal::MatchResult* match, Matrix6d* posterior_covariance,
                                      ScanResult* result) {
  if (options_->odometry_prior) {
    Matrix6d posterior = predicted;
    const internal::MatchResult fine = RefineWithOdometryPrior(
        *source, walls, ToMatrix(guess_sensor), match->transform, predicted.inverse(), &posterior);
    if (fine.converged) {
      match->transform = fine.transform;
      *posterior_covariance = posterior;
    }
    result->iterations += fine.iterations;
  } else if (profile_->refiner != nullptr) {
    const internal::MatchResult fine = profile_->refiner->Align(source, match->transform);
    if (fine.converged) match->transform = fine.transform;
    result->iterations += fine.iterations;
  }
}

// The result's covariance: the scan's point-to-plane information (σ per point) fused with the
// guess's; directions the geometry does not observe keep the guess's uncertainty. Neighbouring
// points' errors are correlated (one surface, one calibration): at most kMaxIndependentRows of
// them count as independent.
Matrix6d ScanRegistrar::Impl::FusedCovariance(const internal::PclCloud& source,
                                              const Eigen::Matrix4f& result,
                                              const Eigen::Vector3d& center,
                                              const Matrix6d& predicted) const {
  int rows = 0;
  Matrix6d h = Information(source, result, center, &rows) /
               (options_->registration_point_sigma_m * options_->registration_point_sigma_m);
  if (rows > kMaxIndependentRows) h *= static_cast<double>(kMaxIndependentRows) / rows;
  return (h + predicted.inverse()).inverse();
}

// Point-to-plane information H = Σ J Jᵀ at the result, J = [n; (q − c) × n / L] (c: the
// guessed sensor position, L: kDegeneracyLengthM, so rotations count as metres at that lever
// arm), over the registration points whose nearest map point (within fitness_inlier_m) is
// planar. A correction is the 6-vector δ = [Δt; ω L] about c in the same coordinates.

Vector6d CorrectionOf(const Eigen::Matrix4f& guess, const Eigen::Matrix4f& result) {
  const Eigen::Matrix3d rg = guess.block<3, 3>(0, 0).cast<double>();
  const Eigen::Matrix3d rr = result.block<3, 3>(0, 0).cast<double>();
  Vector6d delta;
  delta.head<3>() = (result.block<3, 1>(0, 3) - guess.block<3, 1>(0, 3)).cast<double>();
  const Eigen::AngleAxisd rotation(rr * rg.transpose());
  delta.tail<3>() = rotation.axis() * rotation.angle() * kDegeneracyLengthM;
  return delta;
}

// planar_odometry: z, roll and pitch are absolute (from the odometry), never carried in a
// covariance.
void ClearTilt(Matrix6d* covariance) {
  for (int i : {2, 3, 4}) {
    covariance->row(i).setZero();
    covariance->col(i).setZero();
  }
}

// The (x, y, yaw) block of a covariance in correction coordinates (yaw scaled by
// kDegeneracyLengthM there), in metres and radians; and back.
constexpr int kPlanarIndex[3] = {0, 1, 5};
Eigen::Matrix3d PlanarBlock(const Matrix6d& c) {
  Eigen::Matrix3d out;
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) {
      out(a, b) = c(kPlanarIndex[a], kPlanarIndex[b]) /
                  ((a == 2 ? kDegeneracyLengthM : 1.0) * (b == 2 ? kDegeneracyLengthM : 1.0));
    }
  }
  return out;
}
Matrix6d FromPlanarBlock(const Eigen::Matrix3d& c) {
  Matrix6d out = Matrix6d::Zero();
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) {
      out(kPlanarIndex[a], kPlanarIndex[b]) =
          c(a, b) * (a == 2 ? kDegeneracyLengthM : 1.0) * (b == 2 ? kDegeneracyLengthM : 1.0);
    }
  }
  return out;
}

Eigen::Matrix4f ApplyCorrection(const Eigen::Matrix4f& guess, const Vector6d& delta) {
  const Eigen::Vector3d w = delta.tail<3>() / kDegeneracyLengthM;
  const Eigen::Matrix3d dr = w.norm() > 1e-12
                                 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix()
                                 : Eigen::Matrix3d::Identity();
  Eigen::Matrix4f out = Eigen::Matrix4f::Identity();
  out.block<3, 3>(0, 0) = (dr * guess.block<3, 3>(0, 0).cast<double>()).cast<float>();
  out.block<3, 1>(0, 3) = (guess.block<3, 1>(0, 3).cast<double>() + delta.head<3>()).cast<float>();
  return out;
}

Matrix6d ScanRegistrar::Impl::Information(const internal::PclCloud& source,
                                          const Eigen::Matrix4f& result,
                                          const Eigen::Vector3d& center, int* rows) const {
  const float max_sq = static_cast<float>(options_->fitness_inlier_m * options_->fitness_inlier_m);
  Matrix6d h = Matrix6d::Zero();
  size_t index = 0;
  float distance_sq = 0.0f;
  *rows = 0;
  for (const pcl::PointXYZ& p : source) {
    const Eigen::Vector4f q = result * Eigen::Vector4f(p.x, p.y, p.z, 1.0f);
    if (!target_index_.Nearest(q.head<3>(), max_sq, &index, &distance_sq)) continue;
    const Eigen::Vector3d n = target_normals_[index].cast<double>();
    if (n.squaredNorm() < 0.5) continue;
    Vector6d j;
    j.head<3>() = n;
    j.tail<3>() = (q.head<3>().cast<double>() - center).cross(n) / kDegeneracyLengthM;
    h += j * j.transpose();
    ++*rows;
  }
  return h;
}

// Directions whose eigenvalue of H is below degeneracy_min_eigen_ratio × (paired points) are not
// observed by the geometry (a corridor's length): there the correction is dropped and the guess
// (odometry) kept.
Eigen::Matrix4f ScanRegistrar::Impl::ProjectOutDegenerate(const internal::PclCloud& source,
                                                          const Eigen::Matrix4f& guess,
                                                          const Eigen::Matrix4f& result,
                                                          int* degenerate) {
  int rows = 0;
  const Matrix6d h = Information(source, result, guess.block<3, 1>(0, 3).cast<double>(), &rows);
  *degenerate = 0;
  if (rows < 6) return result;
  const Eigen::SelfAdjointEigenSolver<Matrix6d> solver(h);
  Vector6d delta = CorrectionOf(guess, result);
  for (int i = 0; i < 6; ++i) {
    if (solver.eigenvalues()(i) < options_->degeneracy_min_eigen_ratio * rows) {
      const Vector6d v = solver.eigenvectors().col(i);
      delta -= v * v.dot(delta);
      ++*degenerate;
    }
  }
  return *degenerate == 0 ? result : ApplyCorrection(guess, delta);
}

// Gauss-Newton on Σ w (nᵀ(q − m))² / σ² + δᵀ Λ δ: q a registration point placed by the pose, m its
// nearest map point within refine_correspondence_m and n that point's plane normal (points
// whose map neighbour is not planar are skipped), w a Huber weight (k = 2σ); δ the correction
// from the guess, Λ the odometry's information (diagonal; x, y and yaw σ grow with the distance
// driven since the anchor, floored; z, roll, pitch fixed — a ground robot's odometry is planar).
// Point-to-plane residuals carry no information along a plane, so directions the scan does not
// observe (a corridor's length for a camera looking along it, whose floor is out of view) keep
// the odometry instead of sliding towards the end of the known map, which is what NDT's cells
// and point-to-point pairs do there.
// σ of x, y and yaw grow with the distance driven (floored); z, roll, pitch are fixed.
Matrix6d ScanRegistrar::Impl::MotionCovariance(const core::Pose& motion) const {
  const double driven = motion.translation.head<2>().norm();
  const double sigma_xy =
      std::max(options_->odometry_min_sigma_m, options_->odometry_sigma_per_m * driven);
  const double sigma_yaw =
      std::max(options_->odometry_min_sigma_rad, options_->odometry_yaw_sigma_rad_per_m * driven);
  Vector6d sigma;
  sigma << sigma_xy, sigma_xy, options_->odometry_z_sigma_m,
      options_->odometry_tilt_sigma_rad * kDegeneracyLengthM,
      options_->odometry_tilt_sigma_rad * kDegeneracyLengthM, sigma_yaw * kDegeneracyLengthM;
  return sigma.cwiseAbs2().asDiagonal();
}

std::vector<char> ScanRegistrar::Impl::InteriorFlags() const {
  const float leaf = static_cast<float>(options_->submap_leaf_m);
  auto cell = [leaf](const Eigen::Vector3f& p) {
    auto bits = [](float v) {
      return static_cast<uint64_t>(static_cast<int64_t>(std::floor(v)) + (1 << 20)) & 0x1FFFFF;
    };
    const Eigen::Vector3f c = p / leaf;
    return bits(c.x()) << 42 | bits(c.y()) << 21 | bits(c.z());
  };
  std::unordered_set<uint64_t> occupied;
  occupied.reserve(target_->size());
  for (const pcl::PointXYZ& p : *target_) occupied.insert(cell(p.getVector3fMap()));
  const float a = static_cast<float>(kInteriorLeaves) * leaf;
  std::vector<char> interior(target_->size(), 0);
  for (size_t i = 0; i < target_->size(); ++i) {
    const Eigen::Vector3f& n = target_normals_[i];
    if (n.squaredNorm() < 0.5f) continue;
    const Eigen::Vector3f m = (*target_)[i].getVector3fMap();
    const Eigen::Vector3f u = n.unitOrthogonal();
    const Eigen::Vector3f v = n.cross(u);
    interior[i] = occupied.count(cell(m + a * u)) && occupied.count(cell(m - a * u)) &&
                  occupied.count(cell(m + a * v)) && occupied.count(cell(m - a * v));
  }
  return interior;
}

constexpr double kMaxTangentialLeaves = 0.3;  // in submap leaves
constexpr double kHuberSigmas = 2.0;          // the residuals' Huber threshold, in σ
// Fewer pairs than the correction's degrees of freedom: not converged (too little overlap).
constexpr int kMinRefinePairs = 6;

int ScanRegistrar::Impl::PointToPlaneSystem(const internal::PclCloud& source,
                                            const Eigen::Matrix4f& transform, Matrix6d* h,
                                            Vector6d* g) const {
  const double point_sigma = options_->registration_point_sigma_m;
  const double huber = kHuberSigmas * point_sigma;
  const float max_sq =
      static_cast<float>(options_->refine_correspondence_m * options_->refine_correspondence_m);

  const double max_tangential_sq = kMaxTangentialLeaves * kMaxTangentialLeaves *
                                   options_->submap_leaf_m * options_->submap_leaf_m;
  const Eigen::Vector3d center = transform.block<3, 1>(0, 3).cast<double>();
  size_t m = 0;
  float distance_sq = 0.0f;
  int pairs = 0;
  for (const pcl::PointXYZ& p : source) {
    const Eigen::Vector4f q = transform * Eigen::Vector4f(p.x, p.y, p.z, 1.0f);
    if (!target_index_.Nearest(q.head<3>(), max_sq, &m, &distance_sq)) continue;
    const Eigen::Vector3d n = target_normals_[m].cast<double>();
    if (n.squaredNorm() < 0.5) continue;
    const Eigen::Vector3d qd = q.head<3>().cast<double>();
    const Eigen::Vector3d offset = qd - (*target_)[m].getVector3fMap().cast<double>();
    const double r = n.dot(offset);
    // A point beyond the edge of the known surface pairs with the edge's last point, off
    // along the plane: its residual under a slightly tilted normal pulls the scan back onto
    // the known part. Pairs are taken only within the surface.
    if ((offset - r * n).squaredNorm() > max_tangential_sq) continue;
    if (!target_interior_[m]) continue;
    const double w = std::abs(r) <= huber ? 1.0 : huber / std::abs(r);
    Vector6d j;
    j.head<3>() = n;
    j.tail<3>() = (qd - center).cross(n) / kDegeneracyLengthM;
    *h += (w / (point_sigma * point_sigma)) * j * j.transpose();
    *g += (w * r / (point_sigma * point_sigma)) * j;
    ++pairs;
  }
  return pairs;
}

// Manhattan heading: residual = the walls' offset from the axes under the current estimate,
// d/d(step yaw) = 1 (a map-frame yaw turns every wall normal by as much); step yaw is
// step(5) / L in correction coordinates.
void ScanRegistrar::Impl::AddManhattanHeading(const std::vector<Eigen::Vector3f>& walls,
                                              const Eigen::Matrix4f& transform, Matrix6d* h,
                                              Vector6d* g) const {
  double manhattan_offset = 0.0;
  if (manhattan_fixed_ &&
      ManhattanOffset(walls, transform.block<3, 3>(0, 0).cast<double>(), manhattan_axis_rad_,
                      &manhattan_offset) &&
      std::abs(manhattan_offset) <= options_->manhattan_max_offset_rad) {
    const double info = 1.0 / (options_->manhattan_sigma_rad * options_->manhattan_sigma_rad);
    (*h)(5, 5) += info / (kDegeneracyLengthM * kDegeneracyLengthM);
    (*g)(5) += info * manhattan_offset / kDegeneracyLengthM;
  }
}

internal::MatchResult ScanRegistrar::Impl::RefineWithOdometryPrior(
    const internal::PclCloud& source, const std::vector<Eigen::Vector3f>& walls,
    const Eigen::Matrix4f& guess, const Eigen::Matrix4f& start, const Matrix6d& lambda,
    Matrix6d* posterior_covariance) const {
  internal::MatchResult out;
  out.transform = start;
  for (int iteration = 0; iteration < options_->refine_max_iterations; ++iteration) {
    Matrix6d h = Matrix6d::Zero();
    Vector6d g = Vector6d::Zero();
    const int pairs = PointToPlaneSystem(source, out.transform, &h, &g);
    if (pairs < kMinRefinePairs) return out;  // not converged: too little overlap
    AddManhattanHeading(walls, out.transform, &h, &g);
    *posterior_covariance = (h + lambda).inverse();
    const Vector6d delta = CorrectionOf(guess, out.transform);
    const Vector6d step = (h + lambda).ldlt().solve(-(g + lambda * delta));
    out.transform = ApplyCorrection(out.transform, step);
    out.iterations = iteration + 1;
    if (step.head<3>().norm() < options_->transformation_epsilon &&
        step.tail<3>().norm() / kDegeneracyLengthM < options_->transformation_epsilon) {
      break;
    }
  }
  out.converged = out.iterations > 0;
  return out;
}

void ScanRegistrar::Impl::MaybeFixManhattanAxes(const std::vector<Eigen::Vector3f>& walls,
                                                const core::Pose& pose) {
  if (manhattan_fixed_) return;
  double axis = 0.0;
  if (!ManhattanOffset(walls, pose.rotation.toRotationMatrix(), 0.0, &axis)) return;
  manhattan_axis_rad_ = axis;
  manhattan_fixed_ = true;
}

internal::PclCloud::Ptr ScanRegistrar::Impl::KnownOverlap(const internal::PclCloud::Ptr& source,
                                                          const Eigen::Matrix4f& pose) const {
  if (correlative_grid_ == nullptr || correlative_grid_->empty()) return source;
  internal::PclCloud::Ptr known(new internal::PclCloud);
  known->reserve(source->size());
  for (const pcl::PointXYZ& p : *source) {
    const Eigen::Vector4f q = pose * Eigen::Vector4f(p.x, p.y, p.z, 1.0f);
    if (correlative_grid_->Known(q.head<2>())) known->push_back(p);
  }
  if (known->size() < static_cast<size_t>(options_->min_scan_points)) return source;
  return known;
}

Eigen::Matrix4f ScanRegistrar::Impl::CorrelativeStart(const internal::PclCloud& source,
                                                      const Eigen::Matrix4f& guess,
                                                      ScanResult* result) {
  if (correlative_grid_ == nullptr || correlative_grid_->empty()) return guess;
  const Eigen::Matrix3f r = guess.block<3, 3>(0, 0);
  const Eigen::Vector3f t = guess.block<3, 1>(0, 3);
  std::vector<Eigen::Vector3f> points;
  points.reserve(source.size());
  for (const pcl::PointXYZ& p : source) points.push_back(r * p.getVector3fMap() + t);
  const float floor_z = floor_z_;
  const std::vector<Eigen::Vector2f> scan =
      HeightBand(points, floor_z + static_cast<float>(options_->correlative_min_height_m),
                 floor_z + static_cast<float>(options_->correlative_max_height_m));
  if (scan.size() < static_cast<size_t>(options_->min_scan_points)) return guess;
  const Eigen::Vector2f pivot = t.head<2>();
  const absl::StatusOr<CorrelativeResult> found =
      CorrelativeSearch(*correlative_grid_, scan, pivot, search_);
  if (!found.ok()) return guess;  // options were validated; an empty grid was checked above
  result->search_guess_score = found->guess_score;
  result->search_score = found->score;
  result->search_runner_up_score = found->runner_up_score;
  result->search_correction = Eigen::Vector3d(found->dx_m, found->dy_m, found->dyaw_rad);
  // p' = Rz (p − pivot) + pivot + (dx, dy), applied after the guess.
  Eigen::Matrix4f delta = Eigen::Matrix4f::Identity();
  const Eigen::Matrix2f rz = Eigen::Rotation2D<float>(static_cast<float>(found->dyaw_rad)).matrix();
  delta.block<2, 2>(0, 0) = rz;
  delta.block<2, 1>(0, 3) =
      pivot - rz * pivot +
      Eigen::Vector2f(static_cast<float>(found->dx_m), static_cast<float>(found->dy_m));
  return delta * guess;
}

void ScanRegistrar::Impl::Insert(const core::PointCloud& map_points, const core::Pose& sensor) {
  local_map_.Insert(map_points.points, sensor.translation);
  has_map_ = true;
  ++scans_since_target_;
  if (options_->local_map_keep_radius_m > 0.0) Evict(sensor.translation);
}

absl::StatusOr<ScanResult> ScanRegistrar::Impl::AddScan(const core::PointCloud& scan,
                                                        const core::Pose& odometry,
                                                        const core::Pose& extrinsic,
                                                        const ScanContext& context) {
  if (!IsFinite(odometry) || !IsFinite(extrinsic)) {
    return absl::InvalidArgumentError("AddScan: odometry or extrinsic pose is not finite");
  }
  PendingScan s;
  s.start = Clock::now();
  ++scans_added_;
  Begin(context, odometry);
  s.odometry = odometry;
  s.extrinsic = extrinsic;
  s.result.input_points = scan.size();

  s.cloud = Preprocess(scan, options_->preprocess);
  s.result.preprocessed_points = s.cloud.size();
  s.result.times_ms.preprocess = MsSince(s.start);
  if (session_->own_frame && !session_->anchored && !session_->localised) {
    const core::PointCloud odom_points = Transform(s.cloud, odometry * extrinsic);
    if (HoldUnlocalised(
            StructureBand(odom_points.points, odometry.translation.z(), options_->localiser),
            odometry, &s.result)) {
      s.result.times_ms.total = MsSince(s.start);
      return s.result;
    }
  }
  StartAtGuess(&s);
  s.result.other_robot_points = LeaveOutOtherRobots(s.guess_sensor, &s.cloud);

  if (s.cloud.size() < static_cast<size_t>(options_->min_scan_points)) {
    return FinishScan(&s, UnregisteredReason::kTooFewPoints,
                      absl::StrCat(s.cloud.size(), " points after preprocessing, need ",
                                   options_->min_scan_points));
  }
  // With a planar laser the laser holds the heading, better than the walls' axes do: the
  // Manhattan residual is biased by up to 1.4° per frame in the hall (docs/mapping.md), and on the
  // lab's SR4000 + laser runs it raised the frames' rotation RMSE from 0.07° to 0.26°.
  s.manhattan = options_->manhattan_heading && options_->odometry_prior && laser_map_.empty();
  // A retry is placed by a laser scan too when it is re-anchored on one taken where it was (the
  // laser scan of its own time stamp, registered just before it: a session's held scans are
  // released newest first, each frame's laser scan before it).
  const bool laser_ref =
      retry_ ? ref_ != nullptr && ref_->from_laser && SameSpot(ref_->odometry, odometry)
             : session_->anchor_from_laser;
  if (laser_ref && options_->follow_planar_laser) return PlaceByLaser(&s);
  if (!has_map_) return DefineMap(&s);
  if (session_->laser_refused.has_value() &&
      SameSpot(session_->laser_refused->odometry, odometry)) {
    return RefuseWithItsLaserScan(&s);
  }

  // Stop-and-scan: a guess more uncertain than the widest search covers cannot be told from a
  // wrong basin inside the window (lab, drift × 4: accepted 0.9 m off with an 11 m gate).
  // Refused; retried once the robot has a registered scan nearer in odometry.
  // Searched over the whole gate instead (relocate_beyond_window).
  const ScanResult& result = s.result;
  if (!options_->odometry_prior && options_->correlative_search &&
      (result.gate_m > options_->max_search_window_m ||
       result.gate_rad > options_->max_search_window_rad)) {
    if (std::optional<Refusal> refused = Relocate(&s)) {
      return FinishScan(&s, refused->reason, std::move(refused->detail));
    }
  }
  std::vector<Eigen::Vector3f> walls;
  core::Pose corrected_sensor;
  if (std::optional<Refusal> refused = MatchScan(&s, &walls, &corrected_sensor)) {
    return FinishScan(&s, refused->reason, std::move(refused->detail));
  }
  return JudgeMatch(&s, walls, corrected_sensor);
}

void ScanRegistrar::Impl::StartAtGuess(PendingScan* s) {
  ScanResult& result = s->result;
  result.guess = Guess(s->odometry);
  result.pose = result.guess;
  floor_z_ = static_cast<float>(result.guess.translation.z());
  s->guess_sensor = result.guess * s->extrinsic;
  s->pose_sensor = s->guess_sensor;
  s->predicted = Predicted(s->odometry);
  s->posterior_covariance = s->predicted;
  Gate(s->predicted, s->odometry, &result.gate_m, &result.gate_rad);
  result.joined = has_map_ && ref_ == nullptr;
  // Stop-and-scan: the search covers what the odometry allows (up to max_search_window_*), so an
  // answer inside the gate was the best of everything the gate admits.
  search_ = options_->correlative;
  if (!options_->odometry_prior) {
    search_.window_xy_m = std::clamp(result.gate_m, search_.window_xy_m,
                                     std::max(search_.window_xy_m, options_->max_search_window_m));
    search_.window_yaw_rad =
        std::clamp(result.gate_rad, search_.window_yaw_rad,
                   std::max(search_.window_yaw_rad, options_->max_search_window_rad));
  }
}

ScanResult ScanRegistrar::Impl::FinishScan(PendingScan* s, UnregisteredReason reason,
                                           std::string detail) {
  ScanResult& result = s->result;
  result.reason = reason;
  result.detail = std::move(detail);
  result.status =
      reason == UnregisteredReason::kNone ? ScanStatus::kRegistered : ScanStatus::kUnregistered;
  if (result.status == ScanStatus::kRegistered || (options_->insert_unregistered && !retry_)) {
    const Clock::time_point insert_start = Clock::now();
    result.map_points = Transform(s->cloud, s->pose_sensor);
    Insert(result.map_points, s->pose_sensor);
    if (result.status == ScanStatus::kRegistered) {
      AddToFootprint(result.map_points.points, result.pose.translation.z());
    }
    result.times_ms.insert = MsSince(insert_start);
  }
  if (result.status == ScanStatus::kRegistered) {
    // A placed scan's pose is the anchor's composition itself: re-anchoring on it changes
    // nothing, and the laser stays the anchor.
    if (options_->planar_odometry) ClearTilt(&s->posterior_covariance);
    session_->Record(Anchor{result.pose, s->odometry, s->posterior_covariance}, /*live=*/!retry_);
    Track(result.pose);
    if (!options_->follow_planar_laser && !retry_) session_->anchor_from_laser = false;
  }
  result.times_ms.total = MsSince(s->start);
  return result;
}

ScanResult ScanRegistrar::Impl::PlaceByLaser(PendingScan* s) {
  ScanResult& result = s->result;
  result.converged = true;
  result.fitness_rmse_m = session_->laser_fitness_rmse_m;
  result.inlier_ratio = session_->laser_inlier_ratio;
  s->posterior_covariance = ref_->covariance;  // the laser scan's, as it places this one
  if (!has_map_) result.defined_map = true;
  if (session_->laser_placed_at_guess) {
    return FinishScan(s, UnregisteredReason::kNone,
                      "placed by the planar laser (its scan extended the laser map at its guess) "
                      "and the odometry since");
  }
  return FinishScan(
      s, UnregisteredReason::kNone,
      absl::StrFormat("placed by the planar laser (its scan: inliers %.3f, rmse %.4f m) "
                      "and the odometry since",
                      session_->laser_inlier_ratio, session_->laser_fitness_rmse_m));
}

ScanResult ScanRegistrar::Impl::DefineMap(PendingScan* s) {
  if (s->manhattan) {
    MaybeFixManhattanAxes(
        PlanarNormals(VoxelDownsample(s->cloud, options_->registration_leaf_m).points),
        s->guess_sensor);
  }
  s->result.defined_map = true;
  s->result.converged = true;
  s->posterior_covariance.setZero();  // the map frame is this scan's
  return FinishScan(s, UnregisteredReason::kNone, "first scan: defines the map at its guess");
}

std::optional<ScanRegistrar::Impl::Refusal> ScanRegistrar::Impl::Relocate(PendingScan* s) {
  ScanResult& result = s->result;
  std::string why = absl::StrFormat(
      "the odometry allows %.3f m / %.3f rad since the last registered scan, more than the "
      "correlative search covers (%.3f m / %.3f rad)",
      result.gate_m, result.gate_rad, options_->max_search_window_m,
      options_->max_search_window_rad);
  // Not for a session whose odometry frame is its own: its tie to the map is one localisation,
  // and its held scans, released from there, were relocated in a chain (the mixed fleet with
  // people, a map of ToF frames: in 2 of 4 runs one or two LMS200 stops of each robot 2.5 m along a
  // corridor the map held only in part, each answer unique and confirmed from 9 starts).
  const bool relocate = options_->relocate_beyond_window && !session_->own_frame &&
                        result.gate_m <= options_->relocate_max_gate_m;
  const GlobalGrid* grid = relocate ? footprint_.Grid() : nullptr;
  if (grid == nullptr) return Refusal{UnregisteredReason::kAmbiguous, std::move(why)};
  // The scan's vertical structure in the plane of the guess's base (x ahead, origin at the robot).
  const std::vector<Eigen::Vector2f> band =
      StructureBand(Transform(s->cloud, s->guess_sensor).points, result.guess.translation.z(),
                    options_->localiser);
  const double yaw = core::YawOf(result.guess.rotation);
  const Eigen::Rotation2Dd into(-yaw);
  std::vector<Eigen::Vector2f> points;
  points.reserve(band.size());
  for (const Eigen::Vector2f& p : band) {
    points.push_back(
        (into * (p.cast<double>() - result.guess.translation.head<2>())).cast<float>());
  }
  const GlobalSearchOptions& search = options_->localiser.search;
  const GlobalSearchWindow window{
      PlanarPose{result.guess.translation.x(), result.guess.translation.y(), yaw}, result.gate_m,
      std::min(result.gate_rad, M_PI)};
  const absl::StatusOr<GlobalMatch> match = GlobalSearch(*grid, points, search, window);
  if (!match.ok()) {
    return Refusal{UnregisteredReason::kAmbiguous,
                   absl::StrCat(why, "; no global search: ", match.status().message())};
  }
  result.localise_score = match->score;
  result.localise_runner_up_score = match->runner_up_score;
  absl::StrAppendFormat(&why, "; global search within it: %s, %.2f of the points in known space",
                        GlobalMatchFigures(*match), match->known_fraction);
  if (!match->unique) {
    return Refusal{UnregisteredReason::kAmbiguous,
                   absl::StrCat(why, ": ", WhyNotUnique(*match, search))};
  }
  MoveGuess(s, match->pose);
  s->relocation = absl::StrCat(why, ": the guess moved there");
  return std::nullopt;
}

void ScanRegistrar::Impl::MoveGuess(PendingScan* s, const PlanarPose& map_base) {
  ScanResult& result = s->result;
  result.guess = ToMapPose(map_base, &result.guess);  // the guess's height and tilt kept
  result.pose = result.guess;
  s->guess_sensor = result.guess * s->extrinsic;
  s->pose_sensor = s->guess_sensor;
  // x, y and yaw as uncertain as a localisation (correction coordinates: yaw × its lever arm).
  const double sigma_m = options_->localiser.localised_sigma_m;
  const double sigma_yaw = options_->localiser.localised_sigma_rad * kDegeneracyLengthM;
  for (int i : {0, 1, 5}) {
    s->predicted.row(i).setZero();
    s->predicted.col(i).setZero();
  }
  s->predicted(0, 0) = s->predicted(1, 1) = sigma_m * sigma_m;
  s->predicted(5, 5) = sigma_yaw * sigma_yaw;
  s->posterior_covariance = s->predicted;
  result.gate_m = std::max(options_->min_correction_gate_m,
                           options_->correction_gate_sigmas * std::sqrt(2.0) * sigma_m);
  result.gate_rad = std::max(options_->min_correction_gate_rad,
                             options_->correction_gate_sigmas * sigma_yaw / kDegeneracyLengthM);
  search_ = options_->correlative;
}

std::optional<ScanRegistrar::Impl::Refusal> ScanRegistrar::Impl::MatchScan(
    PendingScan* s, std::vector<Eigen::Vector3f>* walls, core::Pose* corrected_sensor) {
  ScanResult& result = s->result;
  if (!EnsureTarget(s->guess_sensor, s->cloud, &result.times_ms.submap)) {
    return Refusal{UnregisteredReason::kEmptySubmap,
                   absl::StrCat("fewer than ", options_->min_scan_points, " map points within ",
                                options_->submap_radius_m, " m of the guess")};
  }
  const Clock::time_point registration_start = Clock::now();
  const core::PointCloud dense =
      CropRange(VoxelDownsample(s->cloud, options_->registration_leaf_m), options_->submap_radius_m,
                std::numeric_limits<int>::max());
  const core::PointCloud source =
      CropRange(dense, options_->submap_radius_m, options_->max_registration_points);
  if (source.size() < static_cast<size_t>(options_->min_scan_points)) {
    result.times_ms.registration = MsSince(registration_start);
    return Refusal{UnregisteredReason::kTooFewPoints,
                   absl::StrCat(source.size(), " registration points within ",
                                options_->submap_radius_m, " m, need ", options_->min_scan_points)};
  }
  *walls = s->manhattan ? PlanarNormals(source.points) : std::vector<Eigen::Vector3f>();
  Register(source, dense, s->guess_sensor, Motion(s->odometry), *walls, s->predicted,
           corrected_sensor, &s->posterior_covariance, &result);
  result.times_ms.registration = MsSince(registration_start);
  return std::nullopt;
}

namespace {

// The figures of a registration, for its ScanResult::detail.
std::string RegistrationFigures(const ScanResult& result, RegistrationMethod method) {
  std::string figures = absl::StrFormat(
      "%s: %d iterations, inliers %.3f, rmse %.4f m, correction %.4f m / %.4f rad (the "
      "odometry allows %.3f m / %.3f rad)%s",
      RegistrationMethodName(method), result.iterations, result.inlier_ratio, result.fitness_rmse_m,
      result.correction_m, result.correction_rad, result.gate_m, result.gate_rad,
      result.joined ? ", joining the map" : "");
  if (result.icp_hypothesis) absl::StrAppend(&figures, ", point-to-plane ICP's hypothesis");
  if (result.search_score > 0.0) {
    absl::StrAppendFormat(&figures, ", search %.3f (runner-up %.3f)", result.search_score,
                          result.search_runner_up_score);
  }
  absl::StrAppendFormat(&figures, ", on planes %.3f (median %.4f m), posterior σ %.4f m / %.4f rad",
                        result.plane_tight_share, result.plane_residual_m, result.posterior_sigma_m,
                        result.posterior_sigma_rad);
  return figures;
}

}  // namespace

ScanResult ScanRegistrar::Impl::JudgeMatch(PendingScan* s,
                                           const std::vector<Eigen::Vector3f>& walls,
                                           core::Pose corrected_sensor) {
  ScanResult& result = s->result;
  core::Pose corrected = corrected_sensor * s->extrinsic.Inverse();
  result.correction_m = (corrected.translation - result.guess.translation).norm();
  result.correction_rad = RotationAngleRad(result.guess.rotation, corrected.rotation);
  std::string figures = RegistrationFigures(result, options_->method);
  if (!s->relocation.empty()) figures = absl::StrCat(s->relocation, "; ", figures);
  if (std::optional<Refusal> refused = CheckAcceptance(corrected_sensor, &figures, &result)) {
    return FinishScan(s, refused->reason, std::move(refused->detail));
  }
  // With the odometry prior the correction is already weighed against the odometry's covariance
  // in the fine stage; the gate is for the matchers alone (stop-and-scan).
  const bool beyond_gate =
      result.correction_m > result.gate_m || result.correction_rad > result.gate_rad;
  const bool uncertain = options_->verify_uncertain && options_->verify_starts > 0 &&
                         (result.gate_m > options_->correlative.window_xy_m ||
                          result.gate_rad > options_->correlative.window_yaw_rad);
  // A relocated guess is verified too: the global search saw the scan's structure in the plane,
  // not the whole scan.
  if (!options_->odometry_prior && (beyond_gate || uncertain || !s->relocation.empty())) {
    const char* why = beyond_gate ? "beyond the odometry's gate"
                      : uncertain ? "a guess more uncertain than the search window"
                                  : "a guess from the global search";
    if (std::optional<Refusal> refused =
            VerifyBeyondGate(s, &corrected_sensor, &corrected, &figures, why)) {
      return FinishScan(s, refused->reason, std::move(refused->detail));
    }
  }
  result.pose = corrected;
  s->pose_sensor = corrected_sensor;
  if (options_->planar_odometry) {  // the scan is placed, reported and carried on level
    result.pose = LevelAboutSensor(corrected_sensor, s->odometry, s->extrinsic);
    s->pose_sensor = result.pose * s->extrinsic;
  }
  if (s->manhattan) MaybeFixManhattanAxes(walls, corrected_sensor);
  return FinishScan(s, UnregisteredReason::kNone, figures);
}

std::optional<ScanRegistrar::Impl::Refusal> ScanRegistrar::Impl::CheckAcceptance(
    const core::Pose& corrected_sensor, std::string* figures, ScanResult* result) const {
  if (!result->converged) return Refusal{UnregisteredReason::kNotConverged, *figures};
  // Only where the odometry leaves more room than the default window: within it, the search's
  // distance cost rightly prefers the basin nearer the guess (a corridor's stops score alike
  // along it; lab seed 1, 10 stops: 3 of them within 0.9 of their runner-up, all right).
  const bool uncertain = result->gate_m > options_->correlative.window_xy_m ||
                         result->gate_rad > options_->correlative.window_yaw_rad;
  if (uncertain && result->search_score > 0.0 &&
      result->search_runner_up_score >= options_->max_runner_up_share * result->search_score) {
    return Refusal{UnregisteredReason::kAmbiguous,
                   absl::StrCat(*figures, "; another basin scores nearly as well")};
  }
  if (result->inlier_ratio < options_->min_inlier_ratio ||
      result->fitness_rmse_m > options_->max_fitness_rmse_m) {
    return Refusal{UnregisteredReason::kPoorFitness, *figures};
  }
  if (result->correction_m > options_->max_correction_m ||
      result->correction_rad > options_->max_correction_rad) {
    return Refusal{UnregisteredReason::kCorrectionTooLarge,
                   absl::StrCat(*figures, "; beyond the bounds ", options_->max_correction_m,
                                " m / ", options_->max_correction_rad, " rad")};
  }
  if (options_->max_see_through_ratio > 0.0 && last_source_ != nullptr) {
    result->see_through_ratio = SeeThroughRatio(*last_source_, ToMatrix(corrected_sensor));
    absl::StrAppendFormat(figures, ", sees through %.3f", result->see_through_ratio);
    if (result->see_through_ratio > options_->max_see_through_ratio) {
      return Refusal{UnregisteredReason::kFreeSpaceConflict, *figures};
    }
  }
  return std::nullopt;
}

std::optional<ScanRegistrar::Impl::Refusal> ScanRegistrar::Impl::VerifyBeyondGate(
    PendingScan* s, core::Pose* corrected_sensor, core::Pose* corrected, std::string* figures,
    const char* why) {
  if (options_->verify_starts == 0) {
    return Refusal{UnregisteredReason::kCorrectionTooLarge, *figures};
  }
  std::string verdict;
  std::optional<Eigen::Matrix4f> majority;
  bool unique = OneBasin(ToMatrix(s->guess_sensor), ToMatrix(*corrected_sensor), s->result.gate_rad,
                         &verdict, &majority);
  absl::StrAppend(figures, "; ", why, ": ", verdict);
  if (!unique && majority.has_value()) {
    unique = AcceptMajority(s, *majority, corrected_sensor, corrected, figures);
  }
  if (!unique) return Refusal{UnregisteredReason::kAmbiguous, *figures};
  return std::nullopt;
}

bool ScanRegistrar::Impl::AcceptMajority(PendingScan* s, const Eigen::Matrix4f& majority,
                                         core::Pose* corrected_sensor, core::Pose* corrected,
                                         std::string* figures) {
  ScanResult& result = s->result;
  const core::Pose alternative = FromMatrix(majority);
  const core::Pose alternative_base = alternative * s->extrinsic.Inverse();
  const double alt_m = (alternative_base.translation - result.guess.translation).norm();
  const double alt_rad = RotationAngleRad(result.guess.rotation, alternative_base.rotation);
  const double see_through =
      options_->max_see_through_ratio > 0.0 ? SeeThroughRatio(*last_source_, majority) : 0.0;
  if (!(alt_m <= options_->max_correction_m && alt_rad <= options_->max_correction_rad &&
        see_through <= options_->max_see_through_ratio)) {
    return false;
  }
  std::string second;
  const bool unique = OneBasin(ToMatrix(s->guess_sensor), majority, result.gate_rad, &second);
  absl::StrAppendFormat(figures,
                        "; most starts agree on a pose %.4f m / %.4f rad from the guess "
                        "(sees through %.3f): %s",
                        alt_m, alt_rad, see_through, second);
  if (unique) {
    *corrected_sensor = alternative;
    *corrected = alternative_base;
    result.correction_m = alt_m;
    result.correction_rad = alt_rad;
    result.see_through_ratio = see_through;
  }
  return unique;
}

double ScanRegistrar::Impl::SeeThroughRatio(const internal::PclCloud& source,
                                            const Eigen::Matrix4f& pose) const {
  if (source.empty() || target_normals_.empty()) return 0.0;
  const float step = static_cast<float>(options_->submap_leaf_m);
  const float near_sq = 0.25f * step * step;
  const float margin = static_cast<float>(options_->see_through_margin_m);
  const Eigen::Matrix3f r = pose.block<3, 3>(0, 0);
  const Eigen::Vector3f origin = pose.block<3, 1>(0, 3);
  const size_t stride =
      std::max<size_t>(1, source.size() / static_cast<size_t>(options_->see_through_rays));
  size_t rays = 0;
  size_t crossed = 0;
  size_t index = 0;
  float distance_sq = 0.0f;
  for (size_t i = 0; i < source.size(); i += stride) {
    const Eigen::Vector3f end = r * source[i].getVector3fMap() + origin;
    const Eigen::Vector3f ray = end - origin;
    const float length = ray.norm();
    if (length <= margin + step) continue;
    const Eigen::Vector3f dir = ray / length;
    ++rays;
    for (float d = step; d < length - margin; d += step) {
      if (!target_index_.Nearest(origin + d * dir, near_sq, &index, &distance_sq)) continue;
      const Eigen::Vector3f& n = target_normals_[index];
      if (n.squaredNorm() > 0.5f && std::abs(n.dot(dir)) > 0.5f) {  // crossed, not grazed
        ++crossed;
        break;
      }
    }
  }
  return rays == 0 ? 0.0 : static_cast<double>(crossed) / static_cast<double>(rays);
}

void ScanRegistrar::Impl::Evict(const Eigen::Vector3d& latest) {
  std::vector<Eigen::Vector3d> keep_near = {latest};
  for (const auto& [name, session] : sessions_) {
    if (session.anchored && scans_added_ - session.last_scan <= kActiveSessionScans) {
      keep_near.push_back(session.anchor.pose.translation);
    }
  }
  local_map_.EvictFarFrom(keep_near, options_->local_map_keep_radius_m);
}

// Fitness, the same for every method: the nearest map point of each registration point.
bool ScanRegistrar::Impl::Fitness(const internal::PclCloud& source, const Eigen::Matrix4f& pose,
                                  double* inlier_ratio, double* rmse_m) const {
  const float max_sq = static_cast<float>(options_->fitness_inlier_m * options_->fitness_inlier_m);
  size_t index = 0;
  float distance_sq = 0.0f;
  size_t inliers = 0;
  double sum_sq = 0.0;
  for (const pcl::PointXYZ& p : source) {
    const Eigen::Vector4f q = pose * Eigen::Vector4f(p.x, p.y, p.z, 1.0f);
    if (target_index_.Nearest(q.head<3>(), max_sq, &index, &distance_sq)) {
      ++inliers;
      sum_sq += distance_sq;
    }
  }
  *inlier_ratio = source.empty() ? 0.0 : static_cast<double>(inliers) / source.size();
  *rmse_m = inliers == 0 ? 0.0 : std::sqrt(sum_sq / static_cast<double>(inliers));
  return inliers > 0;
}

bool ScanRegistrar::Impl::AlignFrom(const internal::PclCloud::Ptr& source,
                                    const Eigen::Matrix4f& start, Eigen::Matrix4f* out,
                                    double* inlier_ratio) {
  if (!matchers_have_target_) SetMatcherTargets();
  Eigen::Matrix4f from = start;
  if (profile_->coarse != nullptr) {
    const internal::MatchResult coarse = profile_->coarse->Align(source, from);
    if (coarse.converged) from = coarse.transform;
  }
  internal::MatchResult match = profile_->matcher->Align(source, from);
  if (match.converged && profile_->refiner != nullptr) {
    const internal::MatchResult fine = profile_->refiner->Align(source, match.transform);
    if (fine.converged) match.transform = fine.transform;
  }
  if (profile_->alternative != nullptr) SecondHypothesis(source, start, &match);
  if (!match.converged) return false;
  *out = match.transform;
  double ratio = 0.0;
  double rmse = 0.0;
  if (!Fitness(*source, match.transform, &ratio, &rmse)) return false;
  if (inlier_ratio != nullptr) *inlier_ratio = ratio;
  return ratio >= options_->min_inlier_ratio && rmse <= options_->max_fitness_rmse_m;
}

namespace {

// The verification's starts (OneBasin) ring the answer at this share of the correction, within
// [kVerifyRingMinM, kVerifyRingMaxM], and turn its yaw alternately by ± this share of the gate
// (at most kMaxVerifyTurnRad).
constexpr double kVerifyRingShare = 0.5;
constexpr double kVerifyRingMinM = 0.1;
constexpr double kVerifyRingMaxM = 0.5;
constexpr double kVerifyTurnShare = 0.5;

// The starts: the guess itself, and `count` poses on a ring around the answer (radius half the
// correction, 0.1..0.5 m) with the yaw turned alternately by ± half the gate.
std::vector<Eigen::Matrix4f> VerifyStarts(const Eigen::Matrix4f& guess,
                                          const Eigen::Matrix4f& answer, double gate_rad,
                                          int count) {
  const double correction = (answer.block<3, 1>(0, 3) - guess.block<3, 1>(0, 3)).norm();
  const float radius = static_cast<float>(
      std::clamp(kVerifyRingShare * correction, kVerifyRingMinM, kVerifyRingMaxM));
  gate_rad = std::min(gate_rad, kMaxVerifyTurnRad);
  std::vector<Eigen::Matrix4f> starts = {guess};
  for (int i = 0; i < count; ++i) {
    const double angle = 2.0 * M_PI * i / count;
    const double yaw = (i % 2 == 0 ? kVerifyTurnShare : -kVerifyTurnShare) * gate_rad;
    Eigen::Matrix4f start = answer;
    const Eigen::Matrix3f turn =
        Eigen::AngleAxisf(static_cast<float>(yaw), Eigen::Vector3f::UnitZ()).toRotationMatrix();
    start.block<3, 3>(0, 0) = turn * answer.block<3, 3>(0, 0);
    start(0, 3) += radius * static_cast<float>(std::cos(angle));
    start(1, 3) += radius * static_cast<float>(std::sin(angle));
    starts.push_back(start);
  }
  return starts;
}

// How far apart two poses are: translation `dt` (m), rotation `da` (rad).
void Apart(const Eigen::Matrix4f& a, const Eigen::Matrix4f& b, double* dt, double* da) {
  *dt = (a.block<3, 1>(0, 3) - b.block<3, 1>(0, 3)).norm();
  const Eigen::Matrix3d dr =
      a.block<3, 3>(0, 0).cast<double>() * b.block<3, 3>(0, 0).cast<double>().transpose();
  *da = Eigen::AngleAxisd(dr).angle();
}

}  // namespace

bool ScanRegistrar::Impl::OneBasin(const Eigen::Matrix4f& guess, const Eigen::Matrix4f& answer,
                                   double gate_rad, std::string* detail,
                                   std::optional<Eigen::Matrix4f>* majority) {
  if (last_source_ == nullptr || last_source_->empty()) {
    *detail = "no registration points to verify with";
    return false;
  }
  const std::vector<Eigen::Matrix4f> starts =
      VerifyStarts(guess, answer, gate_rad, options_->verify_starts);
  int agreed = 0;
  int disagreed = 0;
  double farthest_m = 0.0;
  double farthest_rad = 0.0;
  std::vector<Eigen::Matrix4f> elsewhere;
  // The answer's own inlier ratio: a start that ends in a basin explaining clearly fewer points
  // (a local minimum) does not compete with it.
  double answer_ratio = 0.0;
  double answer_rmse = 0.0;
  Fitness(*last_source_, answer, &answer_ratio, &answer_rmse);
  int weaker = 0;
  for (const Eigen::Matrix4f& start : starts) {
    Eigen::Matrix4f found;
    double ratio = 0.0;
    if (!AlignFrom(last_source_, start, &found, &ratio)) continue;
    double dt = 0.0;
    double da = 0.0;
    Apart(found, answer, &dt, &da);
    if (dt <= options_->verify_agree_m && da <= options_->verify_agree_rad) {
      ++agreed;
    } else if (dt <= kDistinctBasins * options_->verify_agree_m &&
               da <= kDistinctBasins * options_->verify_agree_rad) {
      continue;  // the same basin, a start that stopped short: neither for nor against
    } else if (ratio < kCompetingInlierShare * answer_ratio) {
      ++weaker;
    } else {
      ++disagreed;
      farthest_m = std::max(farthest_m, dt);
      farthest_rad = std::max(farthest_rad, da);
      elsewhere.push_back(found);
    }
  }
  const int needed = kMinAgreeingStarts;
  if (majority != nullptr) *majority = MajorityOf(elsewhere, starts.size());
  *detail = absl::StrFormat(
      "%d of %d starts converged to it, %d to weaker minima, %d elsewhere "
      "as good (up to %.3f m / %.3f rad away)",
      agreed, starts.size(), weaker, disagreed, farthest_m, farthest_rad);
  return disagreed == 0 && agreed >= needed;
}

std::optional<Eigen::Matrix4f> ScanRegistrar::Impl::MajorityOf(
    const std::vector<Eigen::Matrix4f>& elsewhere, size_t starts) const {
  for (const Eigen::Matrix4f& candidate : elsewhere) {
    int votes = 0;
    for (const Eigen::Matrix4f& other : elsewhere) {
      double dt = 0.0;
      double da = 0.0;
      Apart(candidate, other, &dt, &da);
      if (dt <= options_->verify_agree_m && da <= options_->verify_agree_rad) ++votes;
    }
    if (2 * votes > static_cast<int>(starts)) return candidate;
  }
  return std::nullopt;
}

void ScanRegistrar::Impl::SeedLaserScan(const core::PointCloud& scan, const core::Pose& pose,
                                        const core::Pose& extrinsic) {
  const std::vector<Eigen::Vector2d> returns = LaserReturns(scan, extrinsic);
  const Pose2 planar(pose.translation.x(), pose.translation.y(), YawOf(pose.rotation));
  laser_map_.Insert(returns, planar);
  AddLaserToFootprint(returns, planar);
}

absl::StatusOr<ScanResult> ScanRegistrar::Impl::AddPlanarLaserScan(const core::PointCloud& scan,
                                                                   const core::Pose& odometry,
                                                                   const core::Pose& extrinsic,
                                                                   const ScanContext& context) {
  if (!IsFinite(odometry) || !IsFinite(extrinsic)) {
    return absl::InvalidArgumentError(
        "AddPlanarLaserScan: odometry or extrinsic pose is not finite");
  }
  PendingLaserScan s;
  s.start = Clock::now();
  ++scans_added_;
  Begin(context, odometry);
  s.odometry = odometry;
  ScanResult& result = s.result;
  result.input_points = scan.size();
  s.returns = LaserReturns(scan, extrinsic);
  result.preprocessed_points = s.returns.size();
  result.times_ms.preprocess = MsSince(s.start);
  if (session_->own_frame && !session_->anchored && !session_->localised) {
    const Eigen::Rotation2Dd r(YawOf(odometry.rotation));
    std::vector<Eigen::Vector2f> odom_returns;
    odom_returns.reserve(s.returns.size());
    for (const Eigen::Vector2d& q : s.returns) {
      odom_returns.push_back((r * q + odometry.translation.head<2>()).cast<float>());
    }
    if (HoldUnlocalised(odom_returns, odometry, &result)) {
      result.times_ms.total = MsSince(s.start);
      return result;
    }
  }

  result.guess = Guess(odometry);
  result.pose = result.guess;
  const Pose2 guess(result.guess.translation.x(), result.guess.translation.y(),
                    YawOf(result.guess.rotation));
  result.other_robot_points = LeaveOutOtherRobots(guess, &s.returns);
  const int min_points = options_->planar_laser.min_points;
  if (s.returns.size() < static_cast<size_t>(min_points)) {
    return FinishLaserScan(
        &s, UnregisteredReason::kTooFewPoints,
        absl::StrCat(s.returns.size(), " laser returns in the scan plane, need ", min_points),
        guess);
  }
  s.plane_z = result.guess.translation.z() + extrinsic.translation.z();
  if (laser_map_.empty()) {
    if (std::optional<ScanResult> r =
            MatchLaserToStructure(&s, guess, "the laser map's first scan")) {
      return *std::move(r);
    }
    return PlaceAtLaserGuess(&s, guess, Matrix6d::Zero(),
                             "first laser scan: defines the laser map at its guess");
  }
  return MatchLaserScan(&s, guess);
}

std::vector<Eigen::Vector2d> ScanRegistrar::Impl::StructureSlice(const Eigen::Vector2d& centre,
                                                                 double plane_z) const {
  // Two or three leaves of the local map: walls are lines in it, furniture its outline near the
  // laser's height (a 3D scan's voxel centroids lie within a centimetre or two of a wall).
  constexpr double kSliceHalfHeightM = 0.1;
  const double half = std::max(kSliceHalfHeightM, options_->submap_leaf_m);
  const core::PointCloud around = local_map_.Extract(
      Eigen::Vector3d(centre.x(), centre.y(), plane_z), options_->planar_laser.match_radius_m);
  std::vector<Eigen::Vector2d> slice;
  for (const Eigen::Vector3f& p : around.points) {
    if (std::abs(static_cast<double>(p.z()) - plane_z) <= half) {
      slice.push_back(p.head<2>().cast<double>());
    }
  }
  return slice;
}

std::optional<ScanResult> ScanRegistrar::Impl::MatchLaserToStructure(PendingLaserScan* s,
                                                                     const Pose2& guess,
                                                                     const char* why) {
  if (!has_map_ || local_map_.empty()) return std::nullopt;
  const std::vector<Eigen::Vector2d> slice = StructureSlice(guess.head<2>(), s->plane_z);
  PlanarLaserOptions o = options_->planar_laser;
  if (slice.size() < static_cast<size_t>(o.min_points)) return std::nullopt;
  o.confirm_scans = 1;  // the slice is the 3D map's, confirmed already: every voxel at once
  PlanarLaserMap structure(o);
  structure.Insert(slice, Pose2::Zero());
  const Matrix6d predicted = Predicted(s->odometry);
  const PlanarMatch match = structure.Match(s->returns, guess, PlanarBlock(predicted).inverse());
  const double correction_m = (match.pose.head<2>() - guess.head<2>()).norm();
  const double correction_rad = std::abs(core::WrapAngle(match.pose.z() - guess.z()));
  if (!match.converged || match.inlier_ratio < o.min_inlier_ratio ||
      correction_m > o.max_correction_m || correction_rad > o.max_correction_rad) {
    return std::nullopt;
  }
  ScanResult& result = s->result;
  result.converged = true;
  result.iterations = match.iterations;
  result.inlier_ratio = match.inlier_ratio;
  result.fitness_rmse_m = match.rmse_m;
  result.correction_m = correction_m;
  result.correction_rad = correction_rad;
  s->covariance = FromPlanarBlock(match.covariance);
  return FinishLaserScan(
      s, UnregisteredReason::kNone,
      absl::StrFormat("%s, matched against the 3D map's structure in its plane (%d voxels): "
                      "%d iterations, %d pairs, inliers %.3f, rmse %.4f m, correction %.4f m / "
                      "%.4f rad",
                      why, slice.size(), match.iterations, match.pairs, match.inlier_ratio,
                      match.rmse_m, correction_m, correction_rad),
      match.pose);
}

ScanResult ScanRegistrar::Impl::FinishLaserScan(PendingLaserScan* s, UnregisteredReason reason,
                                                std::string detail, const Pose2& pose) {
  ScanResult& result = s->result;
  result.reason = reason;
  result.detail = std::move(detail);
  result.status =
      reason == UnregisteredReason::kNone ? ScanStatus::kRegistered : ScanStatus::kUnregistered;
  if (result.status == ScanStatus::kRegistered) {
    core::Pose planar;
    planar.translation = Eigen::Vector3d(pose.x(), pose.y(), 0.0);
    planar.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(pose.z(), Eigen::Vector3d::UnitZ()));
    result.pose = WithTiltOf(planar, s->odometry);
    const Clock::time_point insert_start = Clock::now();
    laser_map_.Insert(s->returns, pose);
    AddLaserToFootprint(s->returns, pose);
    result.times_ms.insert = MsSince(insert_start);
    session_->Record(Anchor{result.pose, s->odometry, s->covariance, /*from_laser=*/true},
                     /*live=*/!retry_);
    Track(result.pose);
    if (!retry_) {
      session_->anchor_from_laser = true;
      session_->laser_fitness_rmse_m = result.fitness_rmse_m;
      session_->laser_inlier_ratio = result.inlier_ratio;
      session_->laser_placed_at_guess = s->placed_at_guess;
      if (!s->placed_at_guess) {
        session_->laser_sight = Session::LaserSight{s->odometry, result.inlier_ratio};
      }
      session_->laser_lost = false;
    }
  } else if (!retry_) {
    session_->anchor_from_laser = false;  // the next scans are matched, from the older anchor
  }
  session_->laser_refused.reset();
  if (result.status == ScanStatus::kUnregistered && reason != UnregisteredReason::kTooFewPoints) {
    session_->laser_refused = Session::LaserRefusal{s->odometry, reason, result.detail};
  }
  result.times_ms.total = MsSince(s->start);
  return result;
}

ScanResult ScanRegistrar::Impl::PlaceAtLaserGuess(PendingLaserScan* s, const Pose2& guess,
                                                  const Matrix6d& covariance, std::string detail) {
  s->result.converged = true;
  s->result.correction_m = 0.0;
  s->result.correction_rad = 0.0;
  s->placed_at_guess = true;
  s->covariance = covariance;
  return FinishLaserScan(s, UnregisteredReason::kNone, std::move(detail), guess);
}

ScanResult ScanRegistrar::Impl::MatchLaserScan(PendingLaserScan* s, const Pose2& guess) {
  ScanResult& result = s->result;
  // The prior: the anchor's covariance plus the motion's, in (x, y, yaw).
  const Matrix6d predicted = Predicted(s->odometry);
  const Clock::time_point registration_start = Clock::now();
  const PlanarMatch match = laser_map_.Match(s->returns, guess, PlanarBlock(predicted).inverse());
  result.times_ms.registration = MsSince(registration_start);
  result.converged = match.converged;
  result.iterations = match.iterations;
  result.inlier_ratio = match.inlier_ratio;
  result.fitness_rmse_m = match.rmse_m;
  result.correction_m = (match.pose.head<2>() - guess.head<2>()).norm();
  result.correction_rad = std::abs(core::WrapAngle(match.pose.z() - guess.z()));
  const PlanarLaserOptions& o = options_->planar_laser;
  const std::string figures = absl::StrFormat(
      "planar laser: %d iterations, %d pairs, inliers %.3f, rmse %.4f m, correction %.4f m / "
      "%.4f rad",
      match.iterations, match.pairs, match.inlier_ratio, match.rmse_m, result.correction_m,
      result.correction_rad);
  if (!match.converged && match.iterations == 0) {
    return ExtendOrRefuseLaserScan(s, guess, UnregisteredReason::kNotConverged, figures);
  }
  if (!match.converged)
    return FinishLaserScan(s, UnregisteredReason::kNotConverged, figures, guess);
  if (match.inlier_ratio < o.min_inlier_ratio) {
    return ExtendOrRefuseLaserScan(s, guess, UnregisteredReason::kPoorFitness, figures);
  }
  if (result.correction_m > o.max_correction_m || result.correction_rad > o.max_correction_rad) {
    return FinishLaserScan(s, UnregisteredReason::kCorrectionTooLarge, figures, guess);
  }
  if (SuddenLoss(s->odometry, match.iterations, match.inlier_ratio)) {
    return RefuseSuddenLoss(s, figures, guess);
  }
  s->covariance = FromPlanarBlock(match.covariance);
  return FinishLaserScan(s, UnregisteredReason::kNone, figures, match.pose);
}

ScanResult ScanRegistrar::Impl::RefuseSuddenLoss(PendingLaserScan* s, std::string figures,
                                                 const Pose2& guess) {
  session_->laser_lost = true;
  return FinishLaserScan(
      s, UnregisteredReason::kPoorFitness,
      absl::StrFormat(
          "%s; the session's last laser scan matched, %.2f m of odometry before, "
          "explained %.3f of its returns: the map lost at once, a jump of the odometry",
          figures,
          (s->odometry.translation - session_->laser_sight->odometry.translation).head<2>().norm(),
          session_->laser_sight->inlier_ratio),
      guess);
}

ScanResult ScanRegistrar::Impl::ExtendOrRefuseLaserScan(PendingLaserScan* s, const Pose2& guess,
                                                        UnregisteredReason refusal,
                                                        std::string figures) {
  // The scan sees little or none of the laser map: fewer than min_points of its returns lie
  // within correspondence_m of a map line seen from their side (another robot began the map
  // elsewhere), or fewer than min_inlier_ratio of them end within fine_correspondence_m (it sees
  // the edge of another robot's part: the few pairs pulled a route's first scan 13 cm). The
  // guess is built on only when it is as good as the laser's own tracking: the session's first
  // scan (its pose as uploaded, join_sigma_m) or one whose last anchor is a laser
  // scan (a tenth of a second of odometry ago). After a stretch without, the guess carries the
  // camera's drift (decimetres to metres on a ToF camera), and a wall placed there would be a
  // second, wrong copy of one the map may have: refused, as before. Not for a session in its
  // own frame: its guess is a global search's placement (localised_sigma_m), and one run of the
  // own-frame fleet with the rule came out 0.2–0.7 m off (bench/fleet_own_frame.sh, before the
  // robots left each other out of their scans, other_robot_radius_m; not re-tried since).
  if (SuddenLoss(s->odometry, s->result.iterations, s->result.inlier_ratio)) {
    return RefuseSuddenLoss(s, std::move(figures), guess);
  }
  if (std::optional<ScanResult> r =
          MatchLaserToStructure(s, guess, "it sees too little of the laser map")) {
    return *std::move(r);
  }
  const bool extend = options_->planar_laser.extend_where_unmapped && !session_->own_frame &&
                      (!session_->anchored || session_->anchor_from_laser);
  if (!extend) return FinishLaserScan(s, refusal, std::move(figures), guess);
  const Matrix6d covariance = Predicted(s->odometry);
  const double sigma_m = std::sqrt(std::max(covariance(0, 0) + covariance(1, 1), 0.0));
  return PlaceAtLaserGuess(
      s, guess, covariance,
      absl::StrFormat("extends the laser map at its guess (sigma %.3f m): it sees too little of "
                      "the map (%s)",
                      sigma_m, figures));
}

absl::StatusOr<std::unique_ptr<ScanRegistrar>> ScanRegistrar::Create(
    const ScanRegistrarOptions& options, const std::vector<ScanRegistrarOptions>& others) {
  if (absl::Status status = ValidateOptions(options); !status.ok()) return status;
  std::vector<ScanRegistrarOptions> profiles = {options};
  for (const ScanRegistrarOptions& other : others) {
    ScanRegistrarOptions p = other;
    p.submap_leaf_m = options.submap_leaf_m;
    p.local_map_keep_radius_m = options.local_map_keep_radius_m;
    p.planar_laser = options.planar_laser;
    p.localiser = options.localiser;
    p.threads = options.threads;
    if (absl::Status status = ValidateOptions(p); !status.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("sensor profile ", profiles.size(), ": ", status.message()));
    }
    profiles.push_back(std::move(p));
  }
  return std::unique_ptr<ScanRegistrar>(new ScanRegistrar(std::make_unique<Impl>(profiles)));
}

ScanRegistrar::ScanRegistrar(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ScanRegistrar::~ScanRegistrar() = default;

absl::Status ScanRegistrar::CheckProfile(const ScanContext& context) const {
  if (context.profile >= 0 && context.profile < impl_->profiles()) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(
      "sensor profile ", context.profile, " out of range: the registrar has ", impl_->profiles()));
}

absl::StatusOr<ScanResult> ScanRegistrar::AddScan(const core::PointCloud& scan,
                                                  const core::Pose& odometry,
                                                  const core::Pose& extrinsic,
                                                  const ScanContext& context) {
  if (absl::Status status = CheckProfile(context); !status.ok()) return status;
  return WithDetail(impl_->AddScan(scan, odometry, extrinsic, context));
}

absl::StatusOr<ScanResult> ScanRegistrar::AddPlanarLaserScan(const core::PointCloud& scan,
                                                             const core::Pose& odometry,
                                                             const core::Pose& extrinsic,
                                                             const ScanContext& context) {
  if (absl::Status status = CheckProfile(context); !status.ok()) return status;
  return WithDetail(impl_->AddPlanarLaserScan(scan, odometry, extrinsic, context));
}

absl::StatusOr<ScanResult> ScanRegistrar::WithDetail(absl::StatusOr<ScanResult> result) {
  std::string localised = impl_->TakeLocalisedDetail();
  if (result.ok() && result->localised) {
    result->detail = absl::StrCat("localised the session (", localised, "); ", result->detail);
  }
  if (result.ok() && result->other_robot_points > 0) {
    absl::StrAppend(&result->detail, "; ", result->other_robot_points,
                    " points on other robots left out");
  }
  return result;
}

size_t ScanRegistrar::laser_map_points() const { return impl_->laser_map_points(); }

void ScanRegistrar::SeedLaserScan(const core::PointCloud& scan, const core::Pose& pose,
                                  const core::Pose& extrinsic) {
  impl_->SeedLaserScan(scan, pose, extrinsic);
}

void ScanRegistrar::SeedSession(const std::string& session, const core::Pose& pose,
                                const core::Pose& odometry) {
  impl_->SeedSession(session, pose, odometry);
}

void ScanRegistrar::SeedMap(const core::PointCloud& map_points, const core::Pose& last_pose,
                            const core::Pose& last_odometry) {
  impl_->SeedMap(map_points, last_pose, last_odometry);
}

std::vector<ScanRegistrar::Relocalised> ScanRegistrar::RelocaliseHeldSessions() {
  return impl_->RelocaliseHeldSessions();
}

bool ScanRegistrar::relocalising() const { return impl_->relocalising(); }

const ScanRegistrarOptions& ScanRegistrar::options(int profile) const {
  return impl_->options(profile);
}
int ScanRegistrar::profiles() const { return impl_->profiles(); }
int64_t ScanRegistrar::scans_added() const { return impl_->scans_added(); }
size_t ScanRegistrar::local_map_voxels() const { return impl_->local_map_voxels(); }

}  // namespace hybridmap::mapping
