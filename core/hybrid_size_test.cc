#include "core/hybrid_size.h"

#include <gtest/gtest.h>

namespace hybridmap::core {
namespace {

TEST(HybridSizeReportTest, CountsEveryLayerAsDocumented) {
  HybridMap map;
  StructurePlane plane;
  plane.inliers.resize(10);
  plane.outline.resize(4);
  map.planes.push_back(plane);
  ObjectInstance obj;
  obj.id = "obj-000001";     // 10
  obj.model_id = "chair";    // 5
  obj.class_name = "chair";  // 5
  map.objects.push_back(obj);
  TriangleMesh mesh;
  mesh.vertices.resize(3);
  mesh.triangles.resize(1);
  map.meshes.push_back(mesh);
  Cluster cluster;
  cluster.points.resize(7);
  map.clusters.push_back(cluster);
  const HybridSizeReport r = ComputeHybridSizeReport(1000, true, 100, map);
  EXPECT_EQ(r.raw_bytes, 16000u);
  EXPECT_EQ(ComputeHybridSizeReport(1000, false, 100, map).raw_bytes, 12000u);
  EXPECT_EQ(r.downsampled_bytes, 1200u);
  EXPECT_EQ(r.inlier_points, 10u);
  EXPECT_EQ(r.inlier_bytes, 10u * 8);  // 2 float32 in the plane's frame
  EXPECT_EQ(r.outline_bytes, 4u * 8);
  EXPECT_EQ(r.structure_bytes, 8u + 1 + 32 + 14 * 8);
  EXPECT_EQ(r.object_bytes, 56u + 88 + 8 + 20);
  EXPECT_EQ(r.mesh_vertices, 3u);
  EXPECT_EQ(r.mesh_bytes, 16u + 36 + 12);
  EXPECT_EQ(r.cluster_points, 7u);
  EXPECT_EQ(r.cluster_bytes, 8u + 84);
  EXPECT_EQ(r.hybrid_bytes, r.structure_bytes + r.object_bytes + r.mesh_bytes);  // no clusters
  EXPECT_NEAR(r.RawToHybridRatio(), 16000.0 / r.hybrid_bytes, 1e-12);
  EXPECT_NEAR(r.RawToDownsampledRatio(), 16000.0 / 1200, 1e-12);
  const std::string text = FormatHybridSizeReport(r);
  for (const char* line : {"hybrid map", "inliers", "outlines", "objects", "meshes", "clusters"}) {
    EXPECT_NE(text.find(line), std::string::npos) << line << "\n" << text;
  }
  EXPECT_EQ(ComputeHybridSizeReport(0, false, 0, HybridMap{}).RawToHybridRatio(), 0.0);
}

}  // namespace
}  // namespace hybridmap::core
