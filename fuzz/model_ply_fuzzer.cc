// An uploaded model's mesh (Admin.UploadModel; core::ParsePlyMesh with the server's upload
// limits): binary or ASCII PLY from a client.
#include <cstddef>
#include <cstdint>

#include "absl/strings/string_view.h"
#include "core/ply_mesh.h"

namespace {
// engine/hybrid_models.h's kMaxUploadVertices / kMaxUploadTriangles.
constexpr uint32_t kMaxVertices = 200'000;
constexpr uint32_t kMaxFaces = 400'000;
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const absl::string_view bytes(reinterpret_cast<const char*>(data), size);
  auto mesh = hybridmap::core::ParsePlyMesh(bytes, kMaxVertices, kMaxFaces);
  if (!mesh.ok()) return 0;
  if (mesh->vertices.size() > kMaxVertices || mesh->triangles.size() > kMaxFaces) __builtin_trap();
  const int n = static_cast<int>(mesh->vertices.size());
  for (const auto& t : mesh->triangles) {
    if (t.minCoeff() < 0 || t.maxCoeff() >= n) __builtin_trap();  // indices in range, checked
  }
  return 0;
}
