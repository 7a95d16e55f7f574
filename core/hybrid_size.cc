#include "core/hybrid_size.h"

#include <cstdint>

#include "absl/strings/str_format.h"

namespace hybridmap::core {
namespace {

constexpr size_t kPointBytes = 3 * sizeof(float);
constexpr size_t kPlanePointBytes = 2 * sizeof(float);
constexpr size_t kPlaneHeaderBytes = sizeof(uint64_t) + 1 + 4 * sizeof(double);
constexpr size_t kPoseBytes = 7 * sizeof(double);
// size (3 double), bbox (6 double), confidence + rmse (2 double), cluster id.
constexpr size_t kObjectFixedBytes = kPoseBytes + 11 * sizeof(double) + sizeof(uint64_t);
constexpr size_t kTriangleBytes = 3 * sizeof(int32_t);
constexpr size_t kMeshHeaderBytes = 2 * sizeof(uint64_t);

std::string Bytes(size_t bytes) {
  if (bytes < 1024) return absl::StrFormat("%d B", bytes);
  if (bytes < 1024 * 1024) return absl::StrFormat("%.1f KiB", bytes / 1024.0);
  return absl::StrFormat("%.2f MiB", bytes / (1024.0 * 1024.0));
}

}  // namespace

HybridSizeReport ComputeHybridSizeReport(size_t raw_points, bool raw_has_intensity,
                                         size_t downsampled_points, const HybridMap& map) {
  HybridSizeReport r;
  r.raw_points = raw_points;
  r.raw_bytes = raw_points * (kPointBytes + (raw_has_intensity ? sizeof(float) : 0));
  r.downsampled_points = downsampled_points;
  r.downsampled_bytes = downsampled_points * kPointBytes;
  r.planes = map.planes.size();
  for (const StructurePlane& p : map.planes) {
    r.inlier_points += p.inliers.size();
    r.outline_points += p.outline.size();
  }
  r.inlier_bytes = r.inlier_points * kPlanePointBytes;
  r.outline_bytes = r.outline_points * kPlanePointBytes;
  r.structure_bytes = r.planes * kPlaneHeaderBytes + r.inlier_bytes + r.outline_bytes;
  r.objects = map.objects.size();
  for (const ObjectInstance& o : map.objects) {
    r.object_bytes += kObjectFixedBytes + o.id.size() + o.model_id.size() + o.class_name.size();
  }
  r.meshes = map.meshes.size();
  for (const TriangleMesh& m : map.meshes) {
    r.mesh_vertices += m.vertices.size();
    r.mesh_triangles += m.triangles.size();
  }
  r.mesh_bytes = r.meshes * kMeshHeaderBytes + r.mesh_vertices * kPointBytes +
                 r.mesh_triangles * kTriangleBytes;
  r.clusters = map.clusters.size();
  for (const Cluster& c : map.clusters) r.cluster_points += c.points.size();
  r.cluster_bytes = r.clusters * sizeof(uint64_t) + r.cluster_points * kPointBytes;
  r.hybrid_bytes = r.structure_bytes + r.object_bytes + r.mesh_bytes;
  return r;
}

std::string FormatHybridSizeReport(const HybridSizeReport& r) {
  return absl::StrFormat(
             "raw registered cloud   %10d points  %10s\n"
             "downsampled            %10d points  %10s  (%.1fx smaller than raw)\n"
             "hybrid map                                %10s  (%.1fx smaller than raw)\n"
             "  structure  %5d planes                 %10s\n"
             "    inliers           %10d points  %10s\n"
             "    outlines          %10d points  %10s\n"
             "  objects    %5d                        %10s\n"
             "  meshes     %5d  %8d vertices      %10s  (%d triangles)\n",
             r.raw_points, Bytes(r.raw_bytes), r.downsampled_points, Bytes(r.downsampled_bytes),
             r.RawToDownsampledRatio(), Bytes(r.hybrid_bytes), r.RawToHybridRatio(), r.planes,
             Bytes(r.structure_bytes), r.inlier_points, Bytes(r.inlier_bytes), r.outline_points,
             Bytes(r.outline_bytes), r.objects, Bytes(r.object_bytes), r.meshes, r.mesh_vertices,
             Bytes(r.mesh_bytes), r.mesh_triangles) +
         absl::StrFormat("clusters   %5d  %8d points        %10s  (intermediate, not counted)\n",
                         r.clusters, r.cluster_points, Bytes(r.cluster_bytes));
}

}  // namespace hybridmap::core
