// The model library of a map as the service sees it: the server's built-in models (models/,
// read once at start-up) and the models operators upload (Admin.UploadModel, stored per map).
#ifndef HYBRIDMAP_ENGINE_HYBRID_MODELS_H_
#define HYBRIDMAP_ENGINE_HYBRID_MODELS_H_

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "storage/map_store.h"

namespace hybridmap::engine {

// Upload limits (admin.proto UploadModel). The request must also fit kMaxMessageBytes (4 MiB).
inline constexpr size_t kMaxUploadMeshBytes = size_t{3} << 20;
inline constexpr uint32_t kMaxUploadVertices = 200'000;
inline constexpr uint32_t kMaxUploadTriangles = 400'000;
inline constexpr double kMaxModelExtentM = 20.0;  // no furniture is larger
inline constexpr double kMinModelExtentM = 0.01;  // per axis

// Metadata (no mesh bytes) of every model with in_library true in `<models_dir>/library.json`.
// NOT_FOUND / INVALID_ARGUMENT naming the file.
absl::StatusOr<std::vector<storage::ModelRecord>> LoadBuiltinModels(const std::string& models_dir);

// Validates an upload and returns the record to store: ids checked, the PLY parsed (limits
// above), the extent computed. INVALID_ARGUMENT / RESOURCE_EXHAUSTED with the reason.
absl::StatusOr<storage::ModelRecord> ModelFromUpload(const std::string& model_id,
                                                     const std::string& class_name,
                                                     absl::string_view mesh_ply);

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_HYBRID_MODELS_H_
