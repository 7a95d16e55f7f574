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

NaiveHybridResult RunNaiveHybridBaseline(const core::PointCloud& map_points,
                                         const RecognitionLibrary& library, double leaf_m) {
  using Cloud = pcl::PointCloud<pcl::PointXYZ>;
  const auto start = std::chrono::steady_clock::now();
  NaiveHybridResult r;
  Cloud::Ptr raw(new Cloud);
  for (const Eigen::Vector3f& p : map_points.points)
    raw->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  Cloud::Ptr cloud(new Cloud);
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(raw);
  grid.setLeafSize(leaf_m, leaf_m, leaf_m);
  grid.filter(*cloud);
  // RANSAC planes on the whole cloud until less than 30 % is left (PCL's planar tutorial).
  const size_t total = cloud->size();
  while (cloud->size() > 0.3 * total && r.planes < 30) {
    pcl::SACSegmentation<pcl::PointXYZ> seg;
    seg.setOptimizeCoefficients(true);
    seg.setModelType(pcl::SACMODEL_PLANE);
    seg.setMethodType(pcl::SAC_RANSAC);
    seg.setMaxIterations(1000);
    seg.setDistanceThreshold(0.03);
    seg.setInputCloud(cloud);
    pcl::PointIndices::Ptr inliers(new pcl::PointIndices);
    pcl::ModelCoefficients coefficients;
    seg.segment(*inliers, coefficients);
    if (inliers->indices.empty()) break;
    pcl::ExtractIndices<pcl::PointXYZ> extract;
    extract.setInputCloud(cloud);
    extract.setIndices(inliers);
    extract.setNegative(true);
    Cloud::Ptr rest(new Cloud);
    extract.filter(*rest);
    cloud = rest;
    ++r.planes;
  }
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  tree->setInputCloud(cloud);
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
  ec.setClusterTolerance(0.02 > leaf_m * 2 ? 0.02 : leaf_m * 2);
  ec.setMinClusterSize(100);
  ec.setMaxClusterSize(25000);
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  ec.extract(clusters);
  r.clusters = static_cast<int>(clusters.size());
  for (const pcl::PointIndices& c : clusters) {
    Cloud::Ptr part(new Cloud);
    for (int i : c.indices) part->push_back((*cloud)[i]);
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
    pcl::search::KdTree<pcl::PointXYZ>::Ptr t(new pcl::search::KdTree<pcl::PointXYZ>);
    ne.setInputCloud(part);
    ne.setSearchMethod(t);
    ne.setRadiusSearch(0.03);
    pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
    ne.compute(*normals);
    pcl::VFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::VFHSignature308> vfh;
    vfh.setInputCloud(part);
    vfh.setInputNormals(normals);
    vfh.setSearchMethod(t);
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
    if (best < 0.5) ++r.labelled;
    // GP3 with the PCL tutorial's parameters.
    pcl::PointCloud<pcl::PointNormal>::Ptr with(new pcl::PointCloud<pcl::PointNormal>);
    pcl::concatenateFields(*part, *normals, *with);
    pcl::search::KdTree<pcl::PointNormal>::Ptr t2(new pcl::search::KdTree<pcl::PointNormal>);
    t2->setInputCloud(with);
    pcl::GreedyProjectionTriangulation<pcl::PointNormal> gp3;
    gp3.setSearchRadius(0.025 > 3 * leaf_m ? 0.025 : 3 * leaf_m);
    gp3.setMu(2.5);
    gp3.setMaximumNearestNeighbors(100);
    gp3.setMaximumSurfaceAngle(M_PI / 4);
    gp3.setMinimumAngle(M_PI / 18);
    gp3.setMaximumAngle(2 * M_PI / 3);
    gp3.setNormalConsistency(false);
    gp3.setInputCloud(with);
    gp3.setSearchMethod(t2);
    pcl::PolygonMesh mesh;
    gp3.reconstruct(mesh);
    r.triangles += static_cast<int>(mesh.polygons.size());
  }
  r.total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

}  // namespace hybridmap::mapping
