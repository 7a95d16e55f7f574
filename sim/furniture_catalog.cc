#include "sim/furniture_catalog.h"

#include <zip.h>

#include <cstdlib>
#include <map>
#include <sstream>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "tiny_obj_loader.h"

namespace hybridmap::sim {

struct FurnitureCatalog::ZipHandle {
  zip_t* zip = nullptr;
  ~ZipHandle() {
    if (zip != nullptr) zip_discard(zip);
  }
};

namespace {

constexpr char kPropertiesFile[] = "PluginFurnitureCatalog.properties";

absl::StatusOr<float> ParseFloat(const std::string& text, const std::string& what) {
  float value = 0.0f;
  if (!absl::SimpleAtof(text, &value)) {
    return absl::InvalidArgumentError(absl::StrCat("catalog: bad number '", text, "' for ", what));
  }
  return value;
}

}  // namespace

FurnitureCatalog::FurnitureCatalog(std::string path, std::unique_ptr<ZipHandle> zip)
    : path_(std::move(path)), zip_(std::move(zip)) {}

FurnitureCatalog::~FurnitureCatalog() = default;

absl::StatusOr<std::unique_ptr<FurnitureCatalog>> FurnitureCatalog::Open(const std::string& path) {
  int error = 0;
  auto zip = std::make_unique<ZipHandle>();
  zip->zip = zip_open(path.c_str(), ZIP_RDONLY, &error);
  if (zip->zip == nullptr) {
    zip_error_t ze;
    zip_error_init_with_code(&ze, error);
    const std::string message = zip_error_strerror(&ze);
    zip_error_fini(&ze);
    return (error == ZIP_ER_NOENT || error == ZIP_ER_OPEN)
               ? absl::NotFoundError(absl::StrCat("catalog ", path, ": ", message))
               : absl::InvalidArgumentError(absl::StrCat("catalog ", path, ": ", message));
  }
  std::unique_ptr<FurnitureCatalog> catalog(new FurnitureCatalog(path, std::move(zip)));
  absl::StatusOr<std::string> properties = catalog->ReadFile(kPropertiesFile);
  if (!properties.ok()) return properties.status();
  if (absl::Status s = catalog->ParseProperties(*properties); !s.ok()) return s;
  return catalog;
}

absl::StatusOr<std::string> FurnitureCatalog::ReadFile(const std::string& name) const {
  const std::string entry = (!name.empty() && name[0] == '/') ? name.substr(1) : name;
  zip_stat_t st;
  zip_stat_init(&st);
  if (zip_stat(zip_->zip, entry.c_str(), 0, &st) != 0 || (st.valid & ZIP_STAT_SIZE) == 0) {
    return absl::NotFoundError(absl::StrCat(path_, ": no entry ", entry));
  }
  zip_file_t* file = zip_fopen(zip_->zip, entry.c_str(), 0);
  if (file == nullptr) return absl::InternalError(absl::StrCat(path_, ": cannot open ", entry));
  std::string bytes(static_cast<size_t>(st.size), '\0');
  const zip_int64_t n = zip_fread(file, bytes.data(), st.size);
  zip_fclose(file);
  if (n < 0 || static_cast<zip_uint64_t>(n) != st.size) {
    return absl::DataLossError(absl::StrCat(path_, ": short read of ", entry));
  }
  return bytes;
}

absl::Status FurnitureCatalog::ParseProperties(const std::string& text) {
  // Lines `key#N=value`; everything else (comments, other keys) is ignored.
  std::map<int, std::map<std::string, std::string>> by_index;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#' || line[0] == '!') continue;
    const size_t eq = line.find('=');
    const size_t hash = line.find('#');
    if (eq == std::string::npos || hash == std::string::npos || hash > eq) continue;
    int index = 0;
    if (!absl::SimpleAtoi(line.substr(hash + 1, eq - hash - 1), &index)) continue;
    by_index[index][line.substr(0, hash)] = line.substr(eq + 1);
  }
  for (const auto& [index, fields] : by_index) {
    auto get = [&fields = fields](const char* k) {
      auto it = fields.find(k);
      return it == fields.end() ? std::string() : it->second;
    };
    CatalogEntry e;
    e.index = index;
    e.id = get("id");
    e.key = e.id.substr(e.id.find('#') + 1);
    e.name = get("name");
    e.category = get("category");
    e.model = get("model");
    e.creator = get("creator");
    if (e.id.empty() || e.model.empty()) continue;
    for (int k = 0; k < 3; ++k) {
      const char* field = k == 0 ? "width" : (k == 1 ? "depth" : "height");
      absl::StatusOr<float> v = ParseFloat(get(field), absl::StrCat(e.id, " ", field));
      if (!v.ok()) return v.status();
      e.size_cm[k] = *v;
    }
    if (const std::string rot = get("modelRotation"); !rot.empty()) {
      std::vector<std::string> parts = absl::StrSplit(rot, ' ', absl::SkipEmpty());
      if (parts.size() != 9) {
        return absl::InvalidArgumentError(
            absl::StrCat("catalog: modelRotation of ", e.id, " needs 9 numbers"));
      }
      Eigen::Matrix3f m;
      for (int i = 0; i < 9; ++i) {
        absl::StatusOr<float> v = ParseFloat(parts[i], e.id + " modelRotation");
        if (!v.ok()) return v.status();
        m(i / 3, i % 3) = *v;
      }
      e.model_rotation = m;
    }
    entries_.push_back(std::move(e));
  }
  if (entries_.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(path_, ": no furniture in ", kPropertiesFile));
  }
  return absl::OkStatus();
}

absl::StatusOr<CatalogEntry> FurnitureCatalog::Find(const std::string& key) const {
  for (const CatalogEntry& e : entries_) {
    if (e.key == key) return e;
  }
  return absl::NotFoundError(absl::StrCat(path_, ": no furniture '", key, "'"));
}

absl::StatusOr<TriangleMesh> FurnitureCatalog::LoadMesh(const CatalogEntry& entry) const {
  absl::StatusOr<std::string> obj = ReadFile(entry.model);
  if (!obj.ok()) return obj.status();
  std::istringstream stream(*obj);
  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::vector<tinyobj::material_t> materials;
  std::string warn, err;
  // No material reader: geometry only (materials do not change the shape).
  if (!tinyobj::LoadObj(&attrib, &shapes, &materials, &warn, &err, &stream, nullptr, true)) {
    return absl::InvalidArgumentError(absl::StrCat(entry.model, ": ", err));
  }
  // Sweet Home 3D: y up, front towards +z. Ours: z up, front towards -y.
  Eigen::Matrix3f to_z_up;
  to_z_up << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  const Eigen::Matrix3f r =
      entry.model_rotation ? Eigen::Matrix3f(to_z_up * *entry.model_rotation) : to_z_up;
  TriangleMesh mesh;
  const size_t num_vertices = attrib.vertices.size() / 3;
  mesh.vertices.reserve(num_vertices);
  for (size_t i = 0; i < num_vertices; ++i) {
    const Eigen::Vector3f v(attrib.vertices[3 * i], attrib.vertices[3 * i + 1],
                            attrib.vertices[3 * i + 2]);
    mesh.vertices.push_back(r * v);
  }
  for (const tinyobj::shape_t& shape : shapes) {
    const auto& idx = shape.mesh.indices;
    for (size_t f = 0; f + 2 < idx.size(); f += 3) {
      const int a = idx[f].vertex_index, b = idx[f + 1].vertex_index, c = idx[f + 2].vertex_index;
      const int n = static_cast<int>(num_vertices);
      if (a < 0 || b < 0 || c < 0 || a >= n || b >= n || c >= n) continue;
      mesh.triangles.emplace_back(a, b, c);
    }
  }
  if (mesh.triangles.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(entry.model, ": no triangles"));
  }
  // Catalog size (cm, width/depth/height) → model-frame extents (m, x/y/z).
  if (absl::Status s = FitToBox(entry.size_cm / 100.0f, &mesh); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(entry.id, ": ", s.message()));
  }
  return mesh;
}

}  // namespace hybridmap::sim
