// Writes a hybrid map as files other programs open (docs/export.md):
//   vrml  one VRML 2.0 scene: structure planes as PointSets, objects as Transforms of Inlines of
//         their library model (.wrl copied beside the scene), meshes as IndexedFaceSets;
//   gltf  binary glTF 2.0 (.glb): planes as POINTS primitives, one mesh per library model and a
//         node per object, meshes as TRIANGLES, optionally Draco-compressed
//         (KHR_draco_mesh_compression); the map's z-up frame under a root node turning it y-up;
//   ply   one binary PLY: every vertex coloured by layer, faces of objects and meshes;
//   pcd   one binary PCD (x y z rgb): structure inliers, mesh vertices, object model vertices;
//   xml   a scene manifest (layers, files, plane records, object poses) plus its side files.
//
// No network, no database: the caller provides the map and the library models. Thread safety:
// reentrant. Errors: INVALID_ARGUMENT for bad input (non-finite values, index out of range,
// unknown format), FAILED_PRECONDITION when an output path cannot be written, NOT_FOUND for a
// missing model file.
#ifndef HYBRIDMAP_EXPORT_HYBRID_EXPORT_H_
#define HYBRIDMAP_EXPORT_HYBRID_EXPORT_H_

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/hybrid_map.h"

namespace hybridmap::exports {

enum class ExportFormat { kVrml, kGltf, kPly, kPcd, kXml };
inline constexpr const char* kExportFormatNames[] = {"vrml", "gltf", "ply", "pcd", "xml"};
const char* ExportFormatName(ExportFormat format);
bool ParseExportFormat(absl::string_view name, ExportFormat* format);

// A library model an object instance refers to (model frame: origin at the bottom centre, z up).
struct LibraryModel {
  std::string id;
  std::string class_name;
  core::TriangleMesh mesh;  // id/cluster_id unused
  std::string vrml_path;  // the model's .wrl, "" when there is none (an IndexedFaceSet is inlined)
};
using ModelLibrary = std::map<std::string, LibraryModel>;  // by id

struct ExportOptions {
  std::string map_name;     // written into headers and the manifest
  int64_t version = 0;      // map version the content comes from
  bool gltf_draco = false;  // KHR_draco_mesh_compression for triangle meshes
  int draco_quantization_bits = 14;
  bool include_clusters = false;  // clusters as an extra point layer (gltf, ply, pcd, vrml)
};

struct ExportedFile {
  std::string path;
  uint64_t bytes = 0;
};

struct ExportResult {
  std::vector<ExportedFile> files;  // the main file first
  uint64_t total_bytes = 0;
  // Objects whose model is not in the library: written as their bounding box instead.
  std::vector<std::string> objects_without_model;
};

// Writes `map` to `out_path` (the main file; side files beside it, named after its stem).
absl::StatusOr<ExportResult> ExportHybridMap(const core::HybridMap& map,
                                             const ModelLibrary& library, ExportFormat format,
                                             const std::string& out_path,
                                             const ExportOptions& options);

// Reads `<dir>/<id>.ply` (+ `<dir>/<id>.wrl` when present) for every id in `ids`, with the
// class from `<dir>/<id>.json` when present. NOT_FOUND names a missing file.
absl::StatusOr<ModelLibrary> LoadModelLibrary(const std::string& dir,
                                              const std::vector<std::string>& ids);

}  // namespace hybridmap::exports

#endif  // HYBRIDMAP_EXPORT_HYBRID_EXPORT_H_
