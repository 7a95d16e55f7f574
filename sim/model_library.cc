#include "sim/model_library.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"
#include "sim/furniture_catalog.h"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr char kCatalogLicence[] = "CC0-1.0";
constexpr char kDistractorDir[] = "distractors";
constexpr char kIndexFile[] = "library.json";
constexpr int kIndexFormatVersion = 1;
// A model whose extents change more than this in simplification lost a part: refuse it.
constexpr float kMaxSimplifyExtentChange = 0.05f;

double Round(double v, double step) { return std::round(v / step) * step; }

Eigen::Vector3f ClassColour(const std::string& class_name) {
  static const std::map<std::string, Eigen::Vector3f> kColours = {
      {"desk", {0.72f, 0.56f, 0.38f}},         {"table", {0.66f, 0.50f, 0.33f}},
      {"workbench", {0.45f, 0.47f, 0.50f}},    {"chair", {0.20f, 0.25f, 0.45f}},
      {"stool", {0.30f, 0.30f, 0.30f}},        {"bookcase", {0.55f, 0.40f, 0.25f}},
      {"shelf", {0.75f, 0.75f, 0.72f}},        {"cupboard", {0.80f, 0.78f, 0.70f}},
      {"cabinet", {0.70f, 0.72f, 0.75f}},      {"locker", {0.55f, 0.60f, 0.65f}},
      {"dustbin", {0.25f, 0.45f, 0.30f}},      {"whiteboard", {0.95f, 0.95f, 0.95f}},
      {"extinguisher", {0.80f, 0.10f, 0.10f}}, {"pillar", {0.85f, 0.85f, 0.82f}},
      {"robot", {0.90f, 0.20f, 0.15f}}};
  auto it = kColours.find(class_name);
  return it == kColours.end() ? Eigen::Vector3f(0.6f, 0.6f, 0.6f) : it->second;
}

json InfoToJson(const ModelInfo& info, const TriangleMesh& mesh) {
  json j;
  j["id"] = info.id;
  j["class"] = info.class_name;
  j["name"] = info.name;
  j["in_library"] = info.in_library;
  j["size_m"] = {Round(info.size_m.x(), 1e-5), Round(info.size_m.y(), 1e-5),
                 Round(info.size_m.z(), 1e-5)};
  j["source"] = info.source;
  j["creator"] = info.creator;
  j["licence"] = info.licence;
  j["mesh"] = info.id + ".ply";
  j["vrml"] = info.id + ".wrl";
  j["vertices"] = mesh.vertices.size();
  j["triangles"] = mesh.triangles.size();
  j["frame"] = "origin at bottom centre of the bounding box; x width, y depth, z up; front -y";
  return j;
}

absl::StatusOr<ModelInfo> InfoFromJson(const json& j, const std::string& where) {
  try {
    ModelInfo info;
    info.id = j.at("id").get<std::string>();
    info.class_name = j.at("class").get<std::string>();
    info.name = j.at("name").get<std::string>();
    info.in_library = j.at("in_library").get<bool>();
    const auto size = j.at("size_m").get<std::vector<float>>();
    if (size.size() != 3) throw std::runtime_error("size_m needs 3 numbers");
    info.size_m = Eigen::Vector3f(size[0], size[1], size[2]);
    info.source = j.at("source").get<std::string>();
    info.creator = j.at("creator").get<std::string>();
    info.licence = j.at("licence").get<std::string>();
    return info;
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", e.what()));
  }
}

absl::Status WriteModel(const std::string& out_dir, const Model& model) {
  const fs::path dir =
      model.info.in_library ? fs::path(out_dir) : fs::path(out_dir) / kDistractorDir;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec)
    return absl::InternalError(absl::StrCat("cannot create ", dir.string(), ": ", ec.message()));
  const std::vector<std::string> comments = {
      absl::StrCat("hybridmap model ", model.info.id, " (", model.info.class_name, ")"),
      absl::StrCat("source ", model.info.source, ", licence ", model.info.licence)};
  const std::string stem = (dir / model.info.id).string();
  if (absl::Status s = WritePlyMesh(stem + ".ply", model.mesh, comments); !s.ok()) return s;
  if (absl::Status s =
          WriteVrmlMesh(stem + ".wrl", model.mesh, ClassColour(model.info.class_name), comments);
      !s.ok()) {
    return s;
  }
  std::ofstream meta(stem + ".json", std::ios::trunc);
  meta << InfoToJson(model.info, model.mesh).dump(2) << "\n";
  if (!meta.good()) return absl::InternalError(absl::StrCat("write failed: ", stem, ".json"));
  return absl::OkStatus();
}

// Simplifies with the finest cell that meets the triangle budget without changing an extent by
// more than kMaxSimplifyExtentChange (or the coarsest that keeps the extents), then restores the
// exact size.
absl::StatusOr<TriangleMesh> Simplify(const TriangleMesh& mesh, const Eigen::Vector3f& size,
                                      const std::string& id) {
  TriangleMesh best = mesh;
  for (float cell = kMinSimplifyCellM;
       static_cast<int>(best.triangles.size()) > kMaxTrianglesPerModel && cell <= kMaxSimplifyCellM;
       cell *= 1.25f) {
    TriangleMesh candidate = SimplifyByClustering(mesh, cell);
    const Eigen::Vector3f extent = MeshBounds(candidate).sizes();
    const Eigen::Vector3f change = (extent - size).cwiseAbs().cwiseQuotient(size);
    if (change.maxCoeff() > kMaxSimplifyExtentChange) break;
    best = std::move(candidate);
  }
  if (absl::Status s = FitToBox(size, &best); !s.ok()) {
    return absl::InternalError(absl::StrCat(id, ": ", s.message()));
  }
  return best;
}

}  // namespace

const std::vector<CatalogSelection>& DefaultSelection() {
  static const std::vector<CatalogSelection> kSelection = {
      // The library: furniture of an office or lab.
      {"desk", "desk", "desk", true},
      {"lbDesk", "desk_wide", "desk", true},
      {"technicalTable1", "workbench", "workbench", true},
      {"technicalTable2", "workbench_corner", "workbench", true},
      {"table", "table_long", "table", true},
      {"oakTable", "table_square", "table", true},
      {"armchair", "office_chair", "chair", true},
      {"chair", "chair", "chair", true},
      {"plasticChair", "chair_plastic", "chair", true},
      {"stool2", "stool", "stool", true},
      {"bookcase", "bookcase", "bookcase", true},
      {"shelves", "shelf_low", "shelf", true},
      {"verticalShelves", "shelf_tall", "shelf", true},
      {"cupboard", "cupboard", "cupboard", true},
      {"drawersCabinet", "drawer_cabinet", "cabinet", true},
      {"highCabinet", "locker", "locker", true},
      {"dustbin", "dustbin", "dustbin", true},
      {"whiteBoard", "whiteboard", "whiteboard", true},
      {"fireExtinguisher", "fire_extinguisher", "extinguisher", true},
      // Distractors: in the scenes, not in the library.
      {"refrigerator", "refrigerator", "refrigerator", false},
      {"decorativePlant", "plant", "plant", false},
      {"couch", "couch", "couch", false},
      {"crate", "crate", "crate", false},
      {"barrel", "barrel", "barrel", false},
      {"radiator", "radiator", "radiator", false},
      {"box", "box", "box", false},
  };
  return kSelection;
}

std::vector<Model> ProceduralModels() {
  std::vector<Model> models;
  {
    Model pillar;
    pillar.info = {"pillar", "pillar",     "Pillar",    Eigen::Vector3f(0.4f, 0.4f, 3.5f),
                   true,     "procedural", "hybridmap", kCatalogLicence};
    pillar.mesh.AddBox(Eigen::Vector3f(-0.2f, -0.2f, 0.0f), Eigen::Vector3f(0.2f, 0.2f, 3.5f));
    models.push_back(std::move(pillar));
  }
  {
    // A differential-drive base like a Pioneer 3-DX with a mast and a sensor head.
    Model robot;
    robot.info = {
        "mobile_robot", "robot",      "Mobile robot", Eigen::Vector3f(0.50f, 0.44f, 0.60f),
        true,           "procedural", "hybridmap",    kCatalogLicence};
    TriangleMesh& m = robot.mesh;
    m.AddBox(Eigen::Vector3f(-0.22f, -0.19f, 0.06f), Eigen::Vector3f(0.22f, 0.19f, 0.26f));
    m.AddBox(Eigen::Vector3f(-0.25f, -0.15f, 0.26f), Eigen::Vector3f(0.25f, 0.15f, 0.28f));
    for (float side : {-1.0f, 1.0f}) {  // wheels: 16-gon prisms along y
      TriangleMesh wheel;
      wheel.AddCylinder(Eigen::Vector3f::Zero(), 0.095f, 0.05f, 16);
      Eigen::Isometry3f t = Eigen::Isometry3f::Identity();
      t.translate(Eigen::Vector3f(0.0f, side > 0 ? 0.17f : -0.22f, 0.095f));
      t.rotate(Eigen::AngleAxisf(-static_cast<float>(M_PI_2), Eigen::Vector3f::UnitX()));
      m.Append(wheel, t);
    }
    m.AddCylinder(Eigen::Vector3f(0.0f, 0.0f, 0.28f), 0.03f, 0.22f, 12);
    m.AddBox(Eigen::Vector3f(-0.08f, -0.08f, 0.50f), Eigen::Vector3f(0.08f, 0.08f, 0.60f));
    models.push_back(std::move(robot));
  }
  for (Model& model : models) {
    (void)FitToBox(model.info.size_m, &model.mesh);  // sizes above are exact; keeps frames equal
  }
  return models;
}

absl::StatusOr<std::vector<ModelInfo>> BuildLibrary(const LibraryBuildOptions& options) {
  absl::StatusOr<std::unique_ptr<FurnitureCatalog>> catalog =
      FurnitureCatalog::Open(options.catalog_path);
  if (!catalog.ok()) return catalog.status();
  const std::string catalog_name = fs::path(options.catalog_path).filename().string();
  std::vector<Model> models;
  for (const CatalogSelection& sel : DefaultSelection()) {
    absl::StatusOr<CatalogEntry> entry = (*catalog)->Find(sel.catalog_key);
    if (!entry.ok()) return entry.status();
    absl::StatusOr<TriangleMesh> mesh = (*catalog)->LoadMesh(*entry);
    if (!mesh.ok()) return mesh.status();
    Model model;
    model.info = {
        sel.model_id,   sel.class_name,
        entry->name,    entry->size_cm / 100.0f,
        sel.in_library, absl::StrCat("sweethome3d-furniture:", catalog_name, "#", entry->key),
        entry->creator, kCatalogLicence};
    absl::StatusOr<TriangleMesh> simplified = Simplify(*mesh, model.info.size_m, model.info.id);
    if (!simplified.ok()) return simplified.status();
    model.mesh = std::move(*simplified);
    models.push_back(std::move(model));
  }
  for (Model& m : ProceduralModels()) models.push_back(std::move(m));
  std::stable_sort(models.begin(), models.end(), [](const Model& a, const Model& b) {
    return a.info.in_library > b.info.in_library;
  });
  json index;
  index["format"] = "hybridmap.model_library";
  index["version"] = kIndexFormatVersion;
  index["source_catalog"] = catalog_name;
  index["models"] = json::array();
  std::vector<ModelInfo> infos;
  for (const Model& model : models) {
    if (absl::Status s = WriteModel(options.out_dir, model); !s.ok()) return s;
    json entry = InfoToJson(model.info, model.mesh);
    entry["path"] =
        model.info.in_library ? model.info.id : absl::StrCat(kDistractorDir, "/", model.info.id);
    index["models"].push_back(entry);
    infos.push_back(model.info);
  }
  std::ofstream out((fs::path(options.out_dir) / kIndexFile).string(), std::ios::trunc);
  out << index.dump(2) << "\n";
  if (!out.good()) return absl::InternalError(absl::StrCat("cannot write ", kIndexFile));
  return infos;
}

absl::StatusOr<std::vector<ModelInfo>> ReadLibraryIndex(const std::string& library_dir) {
  const std::string path = (fs::path(library_dir) / kIndexFile).string();
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("no model library index ", path));
  json index = json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (index.is_discarded() || !index.contains("models") || !index["models"].is_array()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a model library index"));
  }
  std::vector<ModelInfo> infos;
  for (const json& m : index["models"]) {
    absl::StatusOr<ModelInfo> info = InfoFromJson(m, path);
    if (!info.ok()) return info.status();
    infos.push_back(*info);
  }
  return infos;
}

absl::StatusOr<Model> LoadModel(const std::string& library_dir, const std::string& model_id) {
  for (const fs::path& dir : {fs::path(library_dir), fs::path(library_dir) / kDistractorDir}) {
    const fs::path meta_path = dir / (model_id + ".json");
    std::ifstream in(meta_path);
    if (!in) continue;
    json meta = json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (meta.is_discarded()) {
      return absl::InvalidArgumentError(absl::StrCat(meta_path.string(), ": invalid JSON"));
    }
    absl::StatusOr<ModelInfo> info = InfoFromJson(meta, meta_path.string());
    if (!info.ok()) return info.status();
    absl::StatusOr<TriangleMesh> mesh = ReadPlyMesh((dir / (model_id + ".ply")).string());
    if (!mesh.ok()) return mesh.status();
    return Model{*info, std::move(*mesh)};
  }
  return absl::NotFoundError(absl::StrCat("model '", model_id, "' not in library ", library_dir));
}

}  // namespace hybridmap::sim
