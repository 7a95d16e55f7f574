#include "engine/hybrid_models.h"

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "core/file_io.h"
#include "core/ply_mesh.h"
#include "engine/names.h"

namespace hybridmap::engine {

absl::StatusOr<std::vector<storage::ModelRecord>> LoadBuiltinModels(const std::string& models_dir) {
  const std::string path = models_dir + "/library.json";
  const absl::StatusOr<std::string> text = core::ReadFile(path);
  if (!text.ok()) return absl::NotFoundError(absl::StrCat("cannot read the model library ", path));
  const nlohmann::json doc = nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (!doc.is_object() || !doc.contains("models") || !doc["models"].is_array()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": no \"models\" array"));
  }
  std::vector<storage::ModelRecord> out;
  for (const nlohmann::json& m : doc["models"]) {
    if (!m.is_object() || !m.value("in_library", false)) continue;
    const auto& size = m.contains("size_m") ? m["size_m"] : nlohmann::json();
    if (!m.contains("id") || !m["id"].is_string() || !size.is_array() || size.size() != 3) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": a model without id or size_m"));
    }
    storage::ModelRecord r;
    r.model_id = m["id"].get<std::string>();
    r.class_name = m.value("class", r.model_id);
    r.size_m = {size[0].get<double>(), size[1].get<double>(), size[2].get<double>()};
    r.vertices = m.value("vertices", 0u);
    r.triangles = m.value("triangles", 0u);
    out.push_back(std::move(r));
  }
  return out;
}

absl::StatusOr<storage::ModelRecord> ModelFromUpload(const std::string& model_id,
                                                     const std::string& class_name,
                                                     absl::string_view mesh_ply) {
  if (absl::Status s = ValidateName(model_id, "model_id"); !s.ok()) return s;
  if (absl::Status s = ValidateName(class_name, "class_name"); !s.ok()) return s;
  if (mesh_ply.empty()) return absl::InvalidArgumentError("mesh_ply is empty");
  if (mesh_ply.size() > kMaxUploadMeshBytes) {
    return absl::ResourceExhaustedError(
        absl::StrCat("mesh_ply has ", mesh_ply.size(), " bytes; at most ", kMaxUploadMeshBytes));
  }
  absl::StatusOr<core::TriangleMesh> mesh =
      core::ParsePlyMesh(mesh_ply, kMaxUploadVertices, kMaxUploadTriangles);
  if (!mesh.ok()) {
    return absl::Status(mesh.status().code(), absl::StrCat("mesh_ply of model '", model_id,
                                                           "': ", mesh.status().message()));
  }
  Eigen::Vector3f lo = mesh->vertices[0], hi = mesh->vertices[0];
  for (const Eigen::Vector3f& v : mesh->vertices) {
    lo = lo.cwiseMin(v);
    hi = hi.cwiseMax(v);
  }
  const Eigen::Vector3d extent = (hi - lo).cast<double>();
  if (extent.minCoeff() < kMinModelExtentM || extent.maxCoeff() > kMaxModelExtentM) {
    return absl::InvalidArgumentError(
        absl::StrCat("mesh_ply of model '", model_id, "' spans ", extent.x(), " x ", extent.y(),
                     " x ", extent.z(), " m; each extent must be within ", kMinModelExtentM, "..",
                     kMaxModelExtentM, " m (metres, model frame)"));
  }
  storage::ModelRecord r;
  r.model_id = model_id;
  r.class_name = class_name;
  r.mesh_format = "ply";
  r.vertices = static_cast<uint32_t>(mesh->vertices.size());
  r.triangles = static_cast<uint32_t>(mesh->triangles.size());
  r.size_m = extent;
  r.mesh.assign(mesh_ply.data(), mesh_ply.size());
  r.mesh_bytes = r.mesh.size();
  return r;
}

}  // namespace hybridmap::engine
