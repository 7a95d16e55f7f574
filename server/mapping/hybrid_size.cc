// The paper's size report (raw → downsampled → hybrid map bytes). No PCL.
#include <string>

#include "absl/strings/str_format.h"
#include "server/mapping/hybrid_pass.h"

namespace hybridmap::mapping {
namespace {

constexpr size_t kPointBytes = 3 * sizeof(float);
constexpr size_t kPlaneHeaderBytes = sizeof(uint64_t) + 1 + 4 * sizeof(double);
constexpr size_t kPoseBytes = 7 * sizeof(double);
// size (3 double), bbox (6 double), confidence + rmse (2 double), cluster id.
constexpr size_t kObjectFixedBytes = kPoseBytes + 11 * sizeof(double) + sizeof(uint64_t);
constexpr size_t kTriangleBytes = 3 * sizeof(int32_t);
constexpr size_t kMeshHeaderBytes = 2 * sizeof(uint64_t);

}  // namespace

HybridSizeReport ComputeHybridSizeReport(size_t raw_points, bool raw_has_intensity,
                                         size_t downsampled_points, const core::HybridMap& map) {
  HybridSizeReport r;
  r.raw_points = raw_points;
  r.raw_bytes = raw_points * (kPointBytes + (raw_has_intensity ? sizeof(float) : 0));
  r.downsampled_points = downsampled_points;
  r.downsampled_bytes = downsampled_points * kPointBytes;
  for (const core::StructurePlane& p : map.planes) {
    r.structure_bytes += kPlaneHeaderBytes + (p.inliers.size() + p.outline.size()) * kPointBytes;
  }
  for (const core::ObjectInstance& o : map.objects) {
    r.object_bytes += kObjectFixedBytes + o.id.size() + o.model_id.size() + o.class_name.size();
  }
  for (const core::TriangleMesh& m : map.meshes) {
    r.mesh_bytes +=
        kMeshHeaderBytes + m.vertices.size() * kPointBytes + m.triangles.size() * kTriangleBytes;
  }
  for (const core::Cluster& c : map.clusters) {
    r.cluster_bytes += sizeof(uint64_t) + c.points.size() * kPointBytes;
  }
  r.hybrid_bytes = r.structure_bytes + r.object_bytes + r.mesh_bytes;
  return r;
}

std::string FormatHybridSizeReport(const HybridSizeReport& r) {
  auto mb = [](size_t bytes) { return static_cast<double>(bytes) / (1024.0 * 1024.0); };
  return absl::StrFormat(
      "raw registered cloud  %10zu points  %9.2f MB\n"
      "downsampled           %10zu points  %9.2f MB\n"
      "hybrid map                              %9.2f MB  (%.1fx smaller than raw)\n"
      "  structure                             %9.2f MB\n"
      "  objects                               %9.2f MB\n"
      "  meshes                                %9.2f MB\n"
      "clusters (not counted)                  %9.2f MB\n",
      r.raw_points, mb(r.raw_bytes), r.downsampled_points, mb(r.downsampled_bytes),
      mb(r.hybrid_bytes), r.RawToHybridRatio(), mb(r.structure_bytes), mb(r.object_bytes),
      mb(r.mesh_bytes), mb(r.cluster_bytes));
}

}  // namespace hybridmap::mapping
