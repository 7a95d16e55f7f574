// Surfaces: greedy projection triangulation of unrecognised clusters, convex outlines of planes.
#include <pcl/console/print.h>
#include <pcl/features/normal_3d.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/gp3.h>

#include <algorithm>
#include <cmath>
#include <mutex>

#include "mapping/hybrid/internal.h"

namespace hybridmap::mapping::internal {

namespace {

using PointNormals = pcl::PointCloud<pcl::PointNormal>;

constexpr int kNormalNeighbours = 20;  // k of the clusters' normal estimation
// Greedy projection triangulation angles (PCL's tutorial values).
constexpr double kMaxSurfaceAngleRad = M_PI / 4;
constexpr double kMinTriangleAngleRad = M_PI / 18;
constexpr double kMaxTriangleAngleRad = 2 * M_PI / 3;

// The points with a normal (k nearest), oriented away from the cluster's centroid axis:
// "outside" for convex-ish objects. Points without a normal are left out.
PointNormals::Ptr OrientedNormals(const Points& points) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->resize(points.size());
  for (size_t i = 0; i < points.size(); ++i) (*cloud)[i].getVector3fMap() = points[i];
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  tree->setInputCloud(cloud);
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(cloud);
  ne.setSearchMethod(tree);
  ne.setKSearch(kNormalNeighbours);
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  Eigen::Vector3f centre = Eigen::Vector3f::Zero();
  for (const Eigen::Vector3f& p : points) centre += p;
  centre /= points.size();
  PointNormals::Ptr with_normals(new PointNormals);
  for (size_t i = 0; i < points.size(); ++i) {
    Eigen::Vector3f n = normals[i].getNormalVector3fMap();
    if (!n.allFinite()) continue;
    Eigen::Vector3f out = points[i] - centre;
    out.z() = 0;
    if (n.dot(out) < 0) n = -n;
    pcl::PointNormal pn;
    pn.getVector3fMap() = points[i];
    pn.getNormalVector3fMap() = n;
    with_normals->push_back(pn);
  }
  return with_normals;
}

// The triangles of `polygons` (indices into `with_normals`) with only the vertices they use,
// counter-clockwise seen from outside (the normals' side).
core::TriangleMesh ToMesh(const std::vector<pcl::Vertices>& polygons,
                          const PointNormals& with_normals) {
  core::TriangleMesh mesh;
  std::vector<int> remap(with_normals.size(), -1);
  for (const pcl::Vertices& v : polygons) {
    if (v.vertices.size() != 3) continue;
    Eigen::Vector3i t;
    for (int k = 0; k < 3; ++k) {
      int& r = remap[v.vertices[k]];
      if (r < 0) {
        r = static_cast<int>(mesh.vertices.size());
        mesh.vertices.push_back(with_normals[v.vertices[k]].getVector3fMap());
      }
      t[k] = r;
    }
    // Counter-clockwise seen from outside (the normals' side).
    const Eigen::Vector3f a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const Eigen::Vector3f n = with_normals[v.vertices[0]].getNormalVector3fMap();
    if ((b - a).cross(c - a).dot(n) < 0) std::swap(t[1], t[2]);
    mesh.triangles.push_back(t);
  }
  return mesh;
}

}  // namespace

void QuietPclConsole() {
  static std::once_flag quiet;
  std::call_once(quiet, [] { pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS); });
}

core::TriangleMesh TriangulateCluster(const Points& points, const HybridOptions& o) {
  QuietPclConsole();
  if (points.size() < 3) return core::TriangleMesh();
  const PointNormals::Ptr with_normals = OrientedNormals(points);
  if (with_normals->size() < 3) return core::TriangleMesh();
  pcl::search::KdTree<pcl::PointNormal>::Ptr tree2(new pcl::search::KdTree<pcl::PointNormal>);
  tree2->setInputCloud(with_normals);
  pcl::GreedyProjectionTriangulation<pcl::PointNormal> gp3;
  gp3.setSearchRadius(o.mesh_search_radius_m);
  gp3.setMu(o.mesh_mu);
  gp3.setMaximumNearestNeighbors(o.mesh_max_neighbours);
  gp3.setMaximumSurfaceAngle(kMaxSurfaceAngleRad);
  gp3.setMinimumAngle(kMinTriangleAngleRad);
  gp3.setMaximumAngle(kMaxTriangleAngleRad);
  gp3.setNormalConsistency(false);
  gp3.setInputCloud(with_normals);
  gp3.setSearchMethod(tree2);
  std::vector<pcl::Vertices> polygons;
  gp3.reconstruct(polygons);
  return ToMesh(polygons, *with_normals);
}

Points PlaneOutline(const Points& inliers, const Eigen::Vector4d& coefficients) {
  // Andrew's monotone chain in plane coordinates (u, v) with u × v = n: counter-clockwise
  // seen from the side the normal points to.
  const Eigen::Vector3d n = coefficients.head<3>().normalized();
  const Eigen::Vector3d u =
      (std::abs(n.z()) > 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitZ().cross(n))
          .normalized();
  const Eigen::Vector3d v = n.cross(u);
  std::vector<Eigen::Vector2d> q;
  q.reserve(inliers.size());
  for (const Eigen::Vector3f& p : inliers) {
    const Eigen::Vector3d pd = p.cast<double>();
    q.emplace_back(u.dot(pd), v.dot(pd));
  }
  std::sort(q.begin(), q.end(), [](const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return a.x() != b.x() ? a.x() < b.x() : a.y() < b.y();
  });
  q.erase(std::unique(q.begin(), q.end()), q.end());
  Points out;
  if (q.size() < 3) return out;
  auto cross = [](const Eigen::Vector2d& o, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
  };
  std::vector<Eigen::Vector2d> hull(2 * q.size());
  size_t k = 0;
  for (size_t i = 0; i < q.size(); ++i) {
    while (k >= 2 && cross(hull[k - 2], hull[k - 1], q[i]) <= 0) --k;
    hull[k++] = q[i];
  }
  for (size_t i = q.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && cross(hull[k - 2], hull[k - 1], q[i - 1]) <= 0) --k;
    hull[k++] = q[i - 1];
  }
  hull.resize(k - 1);
  const double offset = -coefficients(3) / coefficients.head<3>().norm();
  for (const Eigen::Vector2d& h : hull) {
    out.push_back((h.x() * u + h.y() * v + offset * n).cast<float>());
  }
  return out;
}

}  // namespace hybridmap::mapping::internal
