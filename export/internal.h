// Shared by the writers of export/ (not part of the library's interface).
#ifndef HYBRIDMAP_EXPORT_INTERNAL_H_
#define HYBRIDMAP_EXPORT_INTERNAL_H_

#include <Eigen/Core>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/file_io.h"
#include "core/plane_kind_name.h"
#include "export/hybrid_export.h"

namespace hybridmap::exports::internal {

Eigen::Vector3f PlaneColour(core::PlaneKind kind);
using core::PlaneKindName;  // "floor", "ceiling", "wall" (core/plane_kind_name.h)
inline const Eigen::Vector3f kObjectColour{0.20f, 0.40f, 0.80f};
inline const Eigen::Vector3f kMeshColour{0.85f, 0.55f, 0.20f};
inline const Eigen::Vector3f kClusterColour{0.45f, 0.75f, 0.45f};

// INVALID_ARGUMENT for non-finite coordinates or poses and triangle indices out of range.
absl::Status ValidateMap(const core::HybridMap& map);

// The object's library model mesh in the map frame, or its bounding box (pose · size) when the
// model is not in `library`; `found` says which.
core::TriangleMesh ObjectMeshInMap(const core::ObjectInstance& object, const ModelLibrary& library,
                                   bool* found);
// An axis-aligned box [-w/2, w/2] × [-d/2, d/2] × [0, h] in the model frame.
core::TriangleMesh BoxMesh(const Eigen::Vector3d& size);

using core::ReadFile;
using core::WriteFile;

// "<dir>/<stem>_<suffix>" for side files of `out_path`, and the same relative to the main file.
std::string SideDir(const std::string& out_path, const std::string& suffix);
std::string SideDirName(const std::string& out_path, const std::string& suffix);

// Format writers; each returns the files it wrote (main file first).
absl::StatusOr<ExportResult> WriteVrml(const core::HybridMap& map, const ModelLibrary& library,
                                       const std::string& out_path, const ExportOptions& options);
absl::StatusOr<ExportResult> WriteGlb(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options);
absl::StatusOr<ExportResult> WritePly(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options);
absl::StatusOr<ExportResult> WritePcd(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options);
absl::StatusOr<ExportResult> WriteXml(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options);

// Binary PCD v0.7 (x y z rgb) and binary PLY (x y z red green blue + faces) of coloured points.
struct ColouredGeometry {
  std::vector<Eigen::Vector3f> points;
  std::vector<Eigen::Vector3f> colours;  // 0..1, one per point
  std::vector<Eigen::Vector3i> triangles;
  void Add(const std::vector<Eigen::Vector3f>& pts, const Eigen::Vector3f& rgb);
  void AddMesh(const core::TriangleMesh& mesh, const Eigen::Vector3f& rgb);
};
std::string EncodePcd(const ColouredGeometry& g, const std::string& comment);
std::string EncodePly(const ColouredGeometry& g, const std::string& comment, bool with_faces);

}  // namespace hybridmap::exports::internal

#endif  // HYBRIDMAP_EXPORT_INTERNAL_H_
