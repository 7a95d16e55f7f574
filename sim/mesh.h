// Triangle meshes of the simulator and the furniture library: building, simplifying, scaling,
// and the two file formats the library ships (binary PLY, VRML 2.0). No PCL, no network.
#ifndef HYBRIDMAP_SIM_MESH_H_
#define HYBRIDMAP_SIM_MESH_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace hybridmap::sim {

// An indexed triangle mesh, metres, in the frame of whoever owns it (a library model: its model
// frame, origin at the centre of the bottom face of its bounding box, x = width, y = depth,
// z = height (up), front facing -y).
struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> triangles;  // indices into `vertices`, counter-clockwise

  bool empty() const { return triangles.empty(); }
  // Appends `other` transformed by `transform` (p_this = transform * p_other).
  void Append(const TriangleMesh& other,
              const Eigen::Isometry3f& transform = Eigen::Isometry3f::Identity());
  // Appends an axis-aligned box (in this mesh's frame) with outward-facing triangles.
  void AddBox(const Eigen::Vector3f& min, const Eigen::Vector3f& max);
  // Appends a closed prism of `sides` faces around the z axis through `base_centre`.
  void AddCylinder(const Eigen::Vector3f& base_centre, float radius, float height, int sides);
};

// Axis-aligned bounds of the vertices that triangles use. `min` > `max` when empty.
Eigen::AlignedBox3f MeshBounds(const TriangleMesh& mesh);

// Rescales and translates `mesh` so that its bounds become exactly [-w/2, w/2] × [-d/2, d/2] ×
// [0, h] (`size` = {w, d, h}, metres). Every extent of the input must be positive.
absl::Status FitToBox(const Eigen::Vector3f& size, TriangleMesh* mesh);

// Vertex-clustering simplification: vertices are merged per cubic cell of `cell_m`, each cell
// represented by the mean of its vertices; triangles that collapse or repeat are removed. The
// result depends only on the input (cells are visited in a fixed order), so it is reproducible.
TriangleMesh SimplifyByClustering(const TriangleMesh& mesh, float cell_m);

// Binary little-endian PLY: `element vertex` (float x y z) and `element face` (uchar count,
// int indices). Deterministic bytes for a given mesh; `comment` lines go in the header.
absl::Status WritePlyMesh(const std::string& path, const TriangleMesh& mesh,
                          const std::vector<std::string>& comments = {});
// Reads what WritePlyMesh writes, and any PLY that core::ParsePlyMesh reads (binary or ASCII,
// triangles only). NOT_FOUND when the file cannot be opened; INVALID_ARGUMENT (or
// RESOURCE_EXHAUSTED over 5 M vertices or faces) names the file and what is wrong.
absl::StatusOr<TriangleMesh> ReadPlyMesh(const std::string& path);

// VRML 2.0 (VRML97) file with one Shape: an IndexedFaceSet with a diffuse colour (0..1 RGB).
// Coordinates are printed with 1 mm precision.
absl::Status WriteVrmlMesh(const std::string& path, const TriangleMesh& mesh,
                           const Eigen::Vector3f& rgb, const std::vector<std::string>& comments);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_MESH_H_
