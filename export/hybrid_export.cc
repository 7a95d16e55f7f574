#include "export/hybrid_export.h"

#include <Eigen/Geometry>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "core/ply_mesh.h"
#include "export/internal.h"

namespace hybridmap::exports {
namespace fs = std::filesystem;
namespace internal {

Eigen::Vector3f PlaneColour(core::PlaneKind kind) {
  switch (kind) {
    case core::PlaneKind::kFloor:
      return {0.55f, 0.50f, 0.45f};
    case core::PlaneKind::kCeiling:
      return {0.90f, 0.90f, 0.88f};
    case core::PlaneKind::kWall:
      return {0.75f, 0.72f, 0.62f};
  }
  return {1.0f, 0.0f, 1.0f};
}

namespace {
absl::Status CheckFinite(const std::vector<Eigen::Vector3f>& pts, const std::string& what) {
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!pts[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": point ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}
}  // namespace

absl::Status ValidateMap(const core::HybridMap& map) {
  for (const auto& p : map.planes) {
    if (absl::Status s = CheckFinite(p.inliers, absl::StrCat("plane ", p.id)); !s.ok()) return s;
    if (absl::Status s = CheckFinite(p.outline, absl::StrCat("plane ", p.id)); !s.ok()) return s;
  }
  for (const auto& o : map.objects) {
    if (absl::Status s = core::ValidatePose(o.pose.translation, o.pose.rotation.coeffs(),
                                            absl::StrCat("object ", o.id, " pose"));
        !s.ok()) {
      return s;
    }
    if (!o.size.allFinite() || (o.size.array() < 0).any()) {
      return absl::InvalidArgumentError(absl::StrCat("object ", o.id, " has a bad size"));
    }
  }
  for (const auto& m : map.meshes) {
    if (absl::Status s = CheckFinite(m.vertices, absl::StrCat("mesh ", m.id)); !s.ok()) return s;
    const int n = static_cast<int>(m.vertices.size());
    for (const auto& t : m.triangles) {
      if ((t.array() < 0).any() || (t.array() >= n).any()) {
        return absl::InvalidArgumentError(
            absl::StrCat("mesh ", m.id, " has a triangle index out of 0..", n - 1));
      }
    }
  }
  for (const auto& c : map.clusters) {
    if (absl::Status s = CheckFinite(c.points, absl::StrCat("cluster ", c.id)); !s.ok()) return s;
  }
  return absl::OkStatus();
}

core::TriangleMesh BoxMesh(const Eigen::Vector3d& size) {
  const Eigen::Vector3f lo(-0.5f * static_cast<float>(size.x()),
                           -0.5f * static_cast<float>(size.y()), 0.0f);
  const Eigen::Vector3f hi(0.5f * static_cast<float>(size.x()), 0.5f * static_cast<float>(size.y()),
                           static_cast<float>(size.z()));
  core::TriangleMesh m;
  for (int i = 0; i < 8; ++i) {
    m.vertices.emplace_back((i & 1) ? hi.x() : lo.x(), (i & 2) ? hi.y() : lo.y(),
                            (i & 4) ? hi.z() : lo.z());
  }
  m.triangles = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                 {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

core::TriangleMesh ObjectMeshInMap(const core::ObjectInstance& object, const ModelLibrary& library,
                                   bool* found) {
  auto it = library.find(object.model_id);
  *found = it != library.end() && !it->second.mesh.triangles.empty();
  core::TriangleMesh m = *found ? it->second.mesh : BoxMesh(object.size);
  const Eigen::Isometry3f t = object.pose.ToIsometry().cast<float>();
  for (Eigen::Vector3f& v : m.vertices) v = t * v;
  return m;
}

std::string SideDirName(const std::string& out_path, const std::string& suffix) {
  return fs::path(out_path).stem().string() + "_" + suffix;
}

std::string SideDir(const std::string& out_path, const std::string& suffix) {
  return (fs::path(out_path).parent_path() / SideDirName(out_path, suffix)).string();
}

void ColouredGeometry::Add(const std::vector<Eigen::Vector3f>& pts, const Eigen::Vector3f& rgb) {
  points.insert(points.end(), pts.begin(), pts.end());
  colours.insert(colours.end(), pts.size(), rgb);
}

void ColouredGeometry::AddMesh(const core::TriangleMesh& mesh, const Eigen::Vector3f& rgb) {
  const int base = static_cast<int>(points.size());
  Add(mesh.vertices, rgb);
  for (const Eigen::Vector3i& t : mesh.triangles) triangles.push_back(t.array() + base);
}

namespace {
uint8_t Byte(float c) {
  return static_cast<uint8_t>(std::lround(std::clamp(c, 0.0f, 1.0f) * 255.0f));
}
template <typename T>
void Append(std::string* out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out->append(b, sizeof(T));
}
}  // namespace

std::string EncodePcd(const ColouredGeometry& g, const std::string& comment) {
  std::string out = absl::StrCat(
      "# .PCD v0.7 - Point Cloud Data file format\n# ", comment,
      "\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH ",
      g.points.size(), "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS ", g.points.size(),
      "\nDATA binary\n");
  for (size_t i = 0; i < g.points.size(); ++i) {
    for (int k = 0; k < 3; ++k) Append<float>(&out, g.points[i][k]);
    // PCL's packed rgb: 0x00RRGGBB reinterpreted as a float.
    const uint32_t rgb = (uint32_t{Byte(g.colours[i].x())} << 16) |
                         (uint32_t{Byte(g.colours[i].y())} << 8) | Byte(g.colours[i].z());
    Append<uint32_t>(&out, rgb);
  }
  return out;
}

std::string EncodePly(const ColouredGeometry& g, const std::string& comment, bool with_faces) {
  std::string out =
      absl::StrCat("ply\nformat binary_little_endian 1.0\ncomment ", comment, "\nelement vertex ",
                   g.points.size(),
                   "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
                   "property uchar green\nproperty uchar blue\n");
  if (with_faces) {
    absl::StrAppend(&out, "element face ", g.triangles.size(),
                    "\nproperty list uchar int vertex_indices\n");
  }
  out += "end_header\n";
  for (size_t i = 0; i < g.points.size(); ++i) {
    for (int k = 0; k < 3; ++k) Append<float>(&out, g.points[i][k]);
    for (int k = 0; k < 3; ++k) Append<uint8_t>(&out, Byte(g.colours[i][k]));
  }
  if (with_faces) {
    for (const Eigen::Vector3i& t : g.triangles) {
      Append<uint8_t>(&out, 3);
      for (int k = 0; k < 3; ++k) Append<int32_t>(&out, t[k]);
    }
  }
  return out;
}

namespace {

// Everything of the map as coloured points and triangles (objects as their model meshes).
ColouredGeometry SceneGeometry(const core::HybridMap& map, const ModelLibrary& library,
                               const ExportOptions& options, ExportResult* result) {
  ColouredGeometry g;
  for (const auto& p : map.planes) g.Add(p.inliers, PlaneColour(p.kind));
  for (const auto& o : map.objects) {
    bool found = false;
    g.AddMesh(ObjectMeshInMap(o, library, &found), kObjectColour);
    if (!found) result->objects_without_model.push_back(o.id);
  }
  for (const auto& m : map.meshes) g.AddMesh(m, kMeshColour);
  if (options.include_clusters) {
    for (const auto& c : map.clusters) g.Add(c.points, kClusterColour);
  }
  return g;
}

std::string Header(const ExportOptions& options) {
  return absl::StrCat("hybridmap map '", options.map_name, "' version ", options.version);
}

}  // namespace

absl::StatusOr<ExportResult> WritePly(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options) {
  ExportResult result;
  const std::string bytes =
      EncodePly(SceneGeometry(map, library, options, &result), Header(options), true);
  if (absl::Status s = WriteFile(out_path, bytes); !s.ok()) return s;
  result.files.push_back({out_path, bytes.size()});
  return result;
}

absl::StatusOr<ExportResult> WritePcd(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options) {
  ExportResult result;
  const std::string bytes =
      EncodePcd(SceneGeometry(map, library, options, &result), Header(options));
  if (absl::Status s = WriteFile(out_path, bytes); !s.ok()) return s;
  result.files.push_back({out_path, bytes.size()});
  return result;
}

}  // namespace internal

const char* ExportFormatName(ExportFormat format) {
  return kExportFormatNames[static_cast<int>(format)];
}

bool ParseExportFormat(absl::string_view name, ExportFormat* format) {
  for (int i = 0; i < 5; ++i) {
    if (name == kExportFormatNames[i]) {
      *format = static_cast<ExportFormat>(i);
      return true;
    }
  }
  return false;
}

absl::StatusOr<ExportResult> ExportHybridMap(const core::HybridMap& map,
                                             const ModelLibrary& library, ExportFormat format,
                                             const std::string& out_path,
                                             const ExportOptions& options) {
  if (out_path.empty()) return absl::InvalidArgumentError("no output path");
  if (absl::Status s = internal::ValidateMap(map); !s.ok()) return s;
  if (options.draco_quantization_bits < 1 || options.draco_quantization_bits > 30) {
    return absl::InvalidArgumentError("draco_quantization_bits must be within 1..30");
  }
  absl::StatusOr<ExportResult> r;
  switch (format) {
    case ExportFormat::kVrml:
      r = internal::WriteVrml(map, library, out_path, options);
      break;
    case ExportFormat::kGltf:
      r = internal::WriteGlb(map, library, out_path, options);
      break;
    case ExportFormat::kPly:
      r = internal::WritePly(map, library, out_path, options);
      break;
    case ExportFormat::kPcd:
      r = internal::WritePcd(map, library, out_path, options);
      break;
    case ExportFormat::kXml:
      r = internal::WriteXml(map, library, out_path, options);
      break;
  }
  if (!r.ok()) return r;
  r->total_bytes = 0;
  for (const ExportedFile& f : r->files) r->total_bytes += f.bytes;
  return r;
}

absl::StatusOr<ModelLibrary> LoadModelLibrary(const std::string& dir,
                                              const std::vector<std::string>& ids) {
  ModelLibrary library;
  for (const std::string& id : ids) {
    if (library.count(id)) continue;
    LibraryModel m;
    m.id = id;
    const fs::path base = fs::path(dir) / id;
    absl::StatusOr<std::string> ply = internal::ReadFile(base.string() + ".ply");
    if (!ply.ok()) return ply.status();
    absl::StatusOr<core::TriangleMesh> mesh = core::ParsePlyMesh(*ply, 5'000'000, 5'000'000);
    if (!mesh.ok()) {
      return absl::Status(mesh.status().code(),
                          absl::StrCat(base.string(), ".ply: ", mesh.status().message()));
    }
    m.mesh = std::move(*mesh);
    if (fs::exists(base.string() + ".wrl")) m.vrml_path = base.string() + ".wrl";
    if (absl::StatusOr<std::string> json = internal::ReadFile(base.string() + ".json"); json.ok()) {
      const nlohmann::json j = nlohmann::json::parse(*json, nullptr, /*allow_exceptions=*/false);
      if (j.is_object() && j.contains("class") && j["class"].is_string()) {
        m.class_name = j["class"].get<std::string>();
      }
    }
    library.emplace(id, std::move(m));
  }
  return library;
}

}  // namespace hybridmap::exports
