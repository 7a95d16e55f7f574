// The furniture library the recognition step matches against, and the distractor models the
// scenes also use: selection, generation (`hybridmap library build`) and loading.
//
// Layout of a library directory (committed under models/):
//   library.json                 index: every model, library and distractors
//   <id>.ply  <id>.wrl  <id>.json   library models (mesh, VRML 2.0, metadata)
//   distractors/<id>.ply .wrl .json catalog objects kept out of the library
// Model frame: origin at the centre of the bottom face of the bounding box, x = width,
// y = depth, z = height (up), front facing -y; metres.
#ifndef HYBRIDMAP_SIM_MODEL_LIBRARY_H_
#define HYBRIDMAP_SIM_MODEL_LIBRARY_H_

#include <Eigen/Core>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/mesh.h"

namespace hybridmap::sim {

struct ModelInfo {
  std::string id;          // "desk": file stem and the id scenes and objects.json use
  std::string class_name;  // "desk", "chair", ... what recognition reports
  std::string name;        // human-readable
  Eigen::Vector3f size_m = Eigen::Vector3f::Zero();  // width (x), depth (y), height (z)
  bool in_library = true;                            // false: a distractor
  std::string source;  // "sweethome3d-furniture:BlendSwap-CC-0.sh3f#desk" or "procedural"
  std::string creator;
  std::string licence;  // SPDX id
};

struct Model {
  ModelInfo info;
  TriangleMesh mesh;  // model frame
};

// What `library build` selects from the catalog: catalog key → model id and class.
struct CatalogSelection {
  const char* catalog_key;
  const char* model_id;
  const char* class_name;
  bool in_library;
};
const std::vector<CatalogSelection>& DefaultSelection();

// Vertex-clustering simplification: cells from kMinSimplifyCellM growing by 25 % up to
// kMaxSimplifyCellM until a model has at most kMaxTrianglesPerModel triangles, as long as no
// extent changes by more than 5 % (a part vanishing); the mesh is then refitted to its size.
inline constexpr float kMinSimplifyCellM = 0.005f;
inline constexpr float kMaxSimplifyCellM = 0.08f;
inline constexpr int kMaxTrianglesPerModel = 2000;

struct LibraryBuildOptions {
  std::string catalog_path;  // a .sh3f file
  std::string out_dir;       // created if missing; existing model files are overwritten
};

// Generates the library and the distractors (see the layout above), byte-for-byte
// reproducible from the same catalog. Returns the models written, library first.
absl::StatusOr<std::vector<ModelInfo>> BuildLibrary(const LibraryBuildOptions& options);

// The procedural models the catalog lacks: "pillar" (0.4 × 0.4 × 3.5 m) and "mobile_robot".
std::vector<Model> ProceduralModels();

// Loads one model (metadata + mesh) from a library directory, library or distractor.
absl::StatusOr<Model> LoadModel(const std::string& library_dir, const std::string& model_id);
// Reads library.json.
absl::StatusOr<std::vector<ModelInfo>> ReadLibraryIndex(const std::string& library_dir);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_MODEL_LIBRARY_H_
