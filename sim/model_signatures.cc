#include "sim/model_signatures.h"

#include <filesystem>

#include "absl/strings/str_cat.h"
#include "mapping/hybrid/pass.h"
#include "sim/model_library.h"

namespace hybridmap::sim {

absl::StatusOr<int> WriteLibrarySignatures(const std::string& models_dir,
                                           const std::string& out_dir) {
  absl::StatusOr<std::vector<ModelInfo>> index = ReadLibraryIndex(models_dir);
  if (!index.ok()) return index.status();
  int written = 0;
  for (const ModelInfo& info : *index) {
    if (!info.in_library) continue;
    absl::StatusOr<Model> model = LoadModel(models_dir, info.id);
    if (!model.ok()) return model.status();
    mapping::ModelMesh mesh;
    mesh.vertices = model->mesh.vertices;
    mesh.triangles = model->mesh.triangles;
    absl::StatusOr<std::vector<mapping::VfhSignature>> signatures =
        mapping::ComputeViewSignatures(mesh, mapping::SignatureOptions{});
    if (!signatures.ok()) {
      return absl::Status(signatures.status().code(),
                          absl::StrCat(info.id, ": ", signatures.status().message()));
    }
    const std::filesystem::path path = std::filesystem::path(out_dir) / (info.id + ".vfh");
    std::filesystem::create_directories(path.parent_path());
    if (absl::Status s = mapping::WriteSignatureFile(path.string(), *signatures); !s.ok()) return s;
    ++written;
  }
  return written;
}

}  // namespace hybridmap::sim
