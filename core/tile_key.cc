#include "core/tile_key.h"

#include "absl/strings/str_cat.h"

namespace hybridmap::core {

const char* LayerName(Layer layer) {
  switch (layer) {
    case Layer::kPoints:
      return "points";
    case Layer::kStructure:
      return "structure";
    case Layer::kObjects:
      return "objects";
    case Layer::kMeshes:
      return "meshes";
    case Layer::kClusters:
      return "clusters";
  }
  return "unknown";
}

bool ParseLayer(const std::string& name, Layer* layer) {
  for (int i = 0; i < kLayerCount; ++i) {
    const auto l = static_cast<Layer>(i);
    if (name == LayerName(l)) {
      *layer = l;
      return true;
    }
  }
  return false;
}

std::string TileKey::ToString() const {
  return absl::StrCat(LayerName(layer), "/", lod, "/", ix, "_", iy, "_", iz);
}

}  // namespace hybridmap::core
