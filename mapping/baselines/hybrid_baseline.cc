#include "mapping/baselines/hybrid_baseline.h"

#include <pcl/features/normal_3d.h>
#include <pcl/features/vfh.h>
#include <pcl/filters/extract_indices.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/sac_segmentation.h>
#include <pcl/surface/gp3.h>

#include <chrono>
#include <limits>

namespace hybridmap::mapping {
namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;
using Normals = pcl::PointCloud<pcl::Normal>;
using Tree = pcl::search::KdTree<pcl::PointXYZ>;

// PCL's planar segmentation tutorial: RANSAC planes (kPlaneDistanceM, kRansacIterations) on the
// whole cloud until less than kLeftFraction of it is left, at most kMaxPlanes of them.
constexpr double kLeftFraction = 0.3;
constexpr int kMaxPlanes = 30;
constexpr int kRansacIterations = 1000;
constexpr double kPlaneDistanceM = 0.03;
// Euclidean clusters: tolerance at least this (else two leaves), sizes in points.
constexpr double kMinClusterToleranceM = 0.02;
constexpr int kMinClusterPoints = 100;
constexpr int kMaxClusterPoints = 25000;
constexpr double kNormalRadiusM = 0.03;
// A cluster is labelled when its normalised VFH is this close (L1) to a library signature.
constexpr double kLabelDistance = 0.5;
// GP3 with the PCL tutorial's parameters: search radius at least this (else three leaves).
constexpr double kMinMeshRadiusM = 0.025;
constexpr double kMeshMu = 2.5;
constexpr int kMeshNeighbours = 100;
constexpr double kMaxSurfaceAngleRad = M_PI / 4;
constexpr double kMinTriangleAngleRad = M_PI / 18;
constexpr double kMaxTriangleAngleRad = 2 * M_PI / 3;

// The map's points VoxelGrid-downsampled to `leaf_m`.
Cloud::Ptr Downsampled(const core::PointCloud& map_points, double leaf_m) {
  Cloud::Ptr raw(new Cloud);
  for (const Eigen::Vector3f& p : map_points.points)
    raw->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  Cloud::Ptr cloud(new Cloud);
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(raw);
  grid.setLeafSize(leaf_m, leaf_m, leaf_m);
  grid.filter(*cloud);
  return cloud;
}

// Removes the largest RANSAC plane's inliers from `cloud` until less than kLeftFraction of it
// is left (at most kMaxPlanes); returns how many planes it removed.
int RemovePlanes(Cloud::Ptr* cloud) {
  int planes = 0;
  const size_t total = (*cloud)->size();
  while ((*cloud)->size() > kLeftFraction * total && planes < kMaxPlanes) {
    pcl::SACSegmentation<pcl::PointXYZ> seg;
    seg.setOptimizeCoefficients(true);
    seg.setModelType(pcl::SACMODEL_PLANE);
    seg.setMethodType(pcl::SAC_RANSAC);
    seg.setMaxIterations(kRansacIterations);
    seg.setDistanceThreshold(kPlaneDistanceM);
    seg.setInputCloud(*cloud);
    pcl::PointIndices::Ptr inliers(new pcl::PointIndices);
    pcl::ModelCoefficients coefficients;
    seg.segment(*inliers, coefficients);
    if (inliers->indices.empty()) break;
    pcl::ExtractIndices<pcl::PointXYZ> extract;
    extract.setInputCloud(*cloud);
    extract.setIndices(inliers);
    extract.setNegative(true);
    Cloud::Ptr rest(new Cloud);
    extract.filter(*rest);
    *cloud = rest;
    ++planes;
  }
  return planes;
}

std::vector<pcl::PointIndices> EuclideanClusters(const Cloud::Ptr& cloud, double leaf_m) {
  Tree::Ptr tree(new Tree);
  tree->setInputCloud(cloud);
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
  ec.setClusterTolerance(kMinClusterToleranceM > leaf_m * 2 ? kMinClusterToleranceM : leaf_m * 2);
  ec.setMinClusterSize(kMinClusterPoints);
  ec.setMaxClusterSize(kMaxClusterPoints);
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  ec.extract(clusters);
  return clusters;
}

// Normals of `part` within kNormalRadiusM; `tree` is left searching `part`.
Normals::Ptr PartNormals(const Cloud::Ptr& part, const Tree::Ptr& tree) {
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(part);
  ne.setSearchMethod(tree);
  ne.setRadiusSearch(kNormalRadiusM);
  Normals::Ptr normals(new Normals);
  ne.compute(*normals);
  return normals;
}

// The L1 distance of `part`'s normalised VFH to the nearest library signature; infinity when
// PCL gives no VFH.
double NearestSignature(const Cloud::Ptr& part, const Normals::Ptr& normals, const Tree::Ptr& tree,
                        const RecognitionLibrary& library) {
  pcl::VFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::VFHSignature308> vfh;
  vfh.setInputCloud(part);
  vfh.setInputNormals(normals);
  vfh.setSearchMethod(tree);
  pcl::PointCloud<pcl::VFHSignature308> sig;
  vfh.compute(sig);
  double best = std::numeric_limits<double>::infinity();
  if (!sig.empty()) {
    double sum = 0;
    for (float v : sig[0].histogram) sum += v;
    for (const RecognitionModel& m : library.models()) {
      for (const VfhSignature& s : m.signatures) {
        double d = 0;
        for (int i = 0; i < kVfhBins; ++i) d += std::abs(sig[0].histogram[i] / sum - s[i]);
        best = std::min(best, d);
      }
    }
  }
  return best;
}

// Triangles of GP3 on `part` with its normals, with the PCL tutorial's parameters.
int Gp3Triangles(const Cloud::Ptr& part, const Normals::Ptr& normals, double leaf_m) {
  pcl::PointCloud<pcl::PointNormal>::Ptr with(new pcl::PointCloud<pcl::PointNormal>);
  pcl::concatenateFields(*part, *normals, *with);
  pcl::search::KdTree<pcl::PointNormal>::Ptr t2(new pcl::search::KdTree<pcl::PointNormal>);
  t2->setInputCloud(with);
  pcl::GreedyProjectionTriangulation<pcl::PointNormal> gp3;
  gp3.setSearchRadius(kMinMeshRadiusM > 3 * leaf_m ? kMinMeshRadiusM : 3 * leaf_m);
  gp3.setMu(kMeshMu);
  gp3.setMaximumNearestNeighbors(kMeshNeighbours);
  gp3.setMaximumSurfaceAngle(kMaxSurfaceAngleRad);
  gp3.setMinimumAngle(kMinTriangleAngleRad);
  gp3.setMaximumAngle(kMaxTriangleAngleRad);
  gp3.setNormalConsistency(false);
  gp3.setInputCloud(with);
  gp3.setSearchMethod(t2);
  pcl::PolygonMesh mesh;
  gp3.reconstruct(mesh);
  return static_cast<int>(mesh.polygons.size());
}

}  // namespace

NaiveHybridResult RunNaiveHybridBaseline(const core::PointCloud& map_points,
                                         const RecognitionLibrary& library, double leaf_m) {
  const auto start = std::chrono::steady_clock::now();
  NaiveHybridResult r;
  Cloud::Ptr cloud = Downsampled(map_points, leaf_m);
  r.planes = RemovePlanes(&cloud);
  const std::vector<pcl::PointIndices> clusters = EuclideanClusters(cloud, leaf_m);
  r.clusters = static_cast<int>(clusters.size());
  for (const pcl::PointIndices& c : clusters) {
    Cloud::Ptr part(new Cloud);
    for (int i : c.indices) part->push_back((*cloud)[i]);
    Tree::Ptr tree(new Tree);
    const Normals::Ptr normals = PartNormals(part, tree);
    if (NearestSignature(part, normals, tree, library) < kLabelDistance) ++r.labelled;
    r.triangles += Gp3Triangles(part, normals, leaf_m);
  }
  r.total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

}  // namespace hybridmap::mapping
