// Read access to a Sweet Home 3D furniture catalog (.sh3f: a zip of OBJ models plus
// PluginFurnitureCatalog.properties with the real dimensions). Zip through libzip, OBJ through
// tinyobjloader. Not thread-safe: one catalog per thread.
#ifndef HYBRIDMAP_SIM_FURNITURE_CATALOG_H_
#define HYBRIDMAP_SIM_FURNITURE_CATALOG_H_

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "sim/mesh.h"

namespace hybridmap::sim {

// Debian's CC-0 catalog, the default source of the furniture library.
inline constexpr char kDefaultCatalogPath[] =
    "/usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f";

// One piece of furniture as the catalog describes it.
struct CatalogEntry {
  int index = 0;         // N of the `key#N` lines
  std::string id;        // "Blend Swap CC-0#desk"
  std::string key;       // "desk": the part of `id` after '#'
  std::string name;      // "Desk"
  std::string category;  // "Office"
  std::string model;     // path inside the zip, "/blendswap-cc-0/desk/desk.obj"
  std::string creator;
  Eigen::Vector3f size_cm = Eigen::Vector3f::Zero();  // width, depth, height
  std::optional<Eigen::Matrix3f> model_rotation;      // applied to the OBJ before scaling
};

class FurnitureCatalog {
 public:
  // Opens a .sh3f file and parses its PluginFurnitureCatalog.properties.
  static absl::StatusOr<std::unique_ptr<FurnitureCatalog>> Open(const std::string& path);
  ~FurnitureCatalog();
  FurnitureCatalog(const FurnitureCatalog&) = delete;
  FurnitureCatalog& operator=(const FurnitureCatalog&) = delete;

  const std::string& path() const { return path_; }
  const std::vector<CatalogEntry>& entries() const { return entries_; }
  // NOT_FOUND when no entry has this key.
  absl::StatusOr<CatalogEntry> Find(const std::string& key) const;
  // The bytes of one file of the zip (leading '/' optional).
  absl::StatusOr<std::string> ReadFile(const std::string& name) const;
  // The entry's OBJ as one mesh in the model frame of sim/mesh.h (Sweet Home 3D's y-up frame
  // turned z-up, the catalog's model rotation applied), fitted to the catalog dimensions.
  absl::StatusOr<TriangleMesh> LoadMesh(const CatalogEntry& entry) const;

 private:
  struct ZipHandle;
  FurnitureCatalog(std::string path, std::unique_ptr<ZipHandle> zip);
  absl::Status ParseProperties(const std::string& text);

  std::string path_;
  std::unique_ptr<ZipHandle> zip_;
  std::vector<CatalogEntry> entries_;  // in catalog order (ascending N)
};

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_FURNITURE_CATALOG_H_
