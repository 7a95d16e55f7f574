#include "export/hybrid_export.h"

#include <Eigen/Geometry>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/str_cat.h"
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

absl::Status WriteFile(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return absl::FailedPreconditionError(absl::StrCat("cannot write ", path));
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) return absl::FailedPreconditionError(absl::StrCat("write failed: ", path));
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open ", path));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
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

// ---- PLY mesh reader -------------------------------------------------------------------------

namespace {

struct PlyProperty {
  std::string name, type, count_type;  // count_type non-empty for lists
};

int TypeSize(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32")
    return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

double ReadBinary(const char* p, const std::string& t) {
  auto get = [p](auto v) {
    std::memcpy(&v, p, sizeof(v));
    return static_cast<double>(v);
  };
  if (t == "char" || t == "int8") return get(int8_t{});
  if (t == "uchar" || t == "uint8") return get(uint8_t{});
  if (t == "short" || t == "int16") return get(int16_t{});
  if (t == "ushort" || t == "uint16") return get(uint16_t{});
  if (t == "int" || t == "int32") return get(int32_t{});
  if (t == "uint" || t == "uint32") return get(uint32_t{});
  if (t == "float" || t == "float32") return get(float{});
  return get(double{});
}

// Reads numbers one by one from the body, binary or ASCII.
class PlyBody {
 public:
  PlyBody(absl::string_view body, bool ascii) : body_(body), ascii_(ascii) {}
  bool Next(const std::string& type, double* v) {
    if (ascii_) {
      while (pos_ < body_.size() && std::isspace(static_cast<unsigned char>(body_[pos_]))) ++pos_;
      if (pos_ >= body_.size()) return false;
      const std::string token(body_.substr(pos_, std::min<size_t>(64, body_.size() - pos_)));
      char* end = nullptr;
      *v = std::strtod(token.c_str(), &end);
      if (end == token.c_str()) return false;
      pos_ += static_cast<size_t>(end - token.c_str());
      return true;
    }
    const int n = TypeSize(type);
    if (body_.size() - pos_ < static_cast<size_t>(n)) return false;
    *v = ReadBinary(body_.data() + pos_, type);
    pos_ += static_cast<size_t>(n);
    return true;
  }

 private:
  absl::string_view body_;
  bool ascii_;
  size_t pos_ = 0;
};

constexpr absl::string_view kPlyEndHeader = "end_header\n";

absl::Status BadPly(const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat("PLY: ", what));
}

// What a PLY header declares: its format, element counts (-1: absent) and properties.
struct PlyLayout {
  std::string format;
  int64_t vertices = -1, faces = -1;
  std::vector<PlyProperty> vprops, fprops;
};

// The header's lines (before end_header) into `out`.
absl::Status ParsePlyHeader(absl::string_view text, PlyLayout* out) {
  std::istringstream header{std::string(text)};
  std::string line, element;
  while (std::getline(header, line)) {
    std::istringstream w(line);
    std::string word;
    w >> word;
    if (word == "format") {
      w >> out->format;
    } else if (word == "element") {
      int64_t n = -1;
      w >> element >> n;
      if (n < 0) return BadPly(absl::StrCat("element '", element, "' has no count"));
      if (element == "vertex")
        out->vertices = n;
      else if (element == "face")
        out->faces = n;
      else
        return BadPly(absl::StrCat("unsupported element '", element, "' (vertex and face only)"));
    } else if (word == "property") {
      PlyProperty p;
      w >> p.type;
      if (p.type == "list") w >> p.count_type >> p.type;
      w >> p.name;
      if (TypeSize(p.type) == 0 || (!p.count_type.empty() && TypeSize(p.count_type) == 0)) {
        return BadPly(absl::StrCat("unknown property type in '", line, "'"));
      }
      (element == "vertex" ? out->vprops : out->fprops).push_back(p);
    }
  }
  return absl::OkStatus();
}

// A layout ParsePlyMesh reads: binary little-endian or ASCII, vertices starting with x y z, faces
// with one list of indices, within the limits.
absl::Status CheckPlyLayout(const PlyLayout& l, uint32_t max_vertices, uint32_t max_faces) {
  if (l.format != "binary_little_endian" && l.format != "ascii") {
    return BadPly(
        absl::StrCat("format '", l.format, "' is not supported (binary_little_endian, ascii)"));
  }
  if (l.vertices <= 0 || l.faces <= 0) {
    return BadPly("needs a vertex and a face element, both non-empty");
  }
  if (l.vertices > max_vertices || l.faces > max_faces) {
    return absl::ResourceExhaustedError(absl::StrCat("PLY has ", l.vertices, " vertices and ",
                                                     l.faces, " faces; the limit is ", max_vertices,
                                                     " and ", max_faces));
  }
  if (l.vprops.size() < 3 || l.vprops[0].name != "x" || l.vprops[1].name != "y" ||
      l.vprops[2].name != "z" || !l.vprops[0].count_type.empty()) {
    return BadPly("vertex must start with x y z");
  }
  if (l.fprops.size() != 1 || l.fprops[0].count_type.empty()) {
    return BadPly("face must have exactly one list property (vertex_indices)");
  }
  return absl::OkStatus();
}

// The vertices' x y z (finite); their other properties are read and dropped.
absl::Status ReadPlyVertices(const PlyLayout& l, PlyBody* body, core::TriangleMesh* mesh) {
  mesh->vertices.resize(static_cast<size_t>(l.vertices));
  for (int64_t i = 0; i < l.vertices; ++i) {
    for (size_t k = 0; k < l.vprops.size(); ++k) {
      double v = 0;
      if (l.vprops[k].count_type.size() || !body->Next(l.vprops[k].type, &v)) {
        return BadPly(absl::StrCat("truncated in vertex ", i));
      }
      if (k < 3) {
        mesh->vertices[static_cast<size_t>(i)][static_cast<int>(k)] = static_cast<float>(v);
      }
    }
    if (!mesh->vertices[static_cast<size_t>(i)].allFinite()) {
      return BadPly(absl::StrCat("vertex ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

// The faces, triangles only, each index below the vertex count.
absl::Status ReadPlyFaces(const PlyLayout& l, PlyBody* body, core::TriangleMesh* mesh) {
  mesh->triangles.resize(static_cast<size_t>(l.faces));
  for (int64_t f = 0; f < l.faces; ++f) {
    double n = 0;
    if (!body->Next(l.fprops[0].count_type, &n))
      return BadPly(absl::StrCat("truncated in face ", f));
    if (n != 3) return BadPly(absl::StrCat("face ", f, " has ", n, " corners; triangles only"));
    for (int k = 0; k < 3; ++k) {
      double idx = 0;
      if (!body->Next(l.fprops[0].type, &idx)) {
        return BadPly(absl::StrCat("truncated in face ", f));
      }
      if (idx < 0 || idx >= static_cast<double>(l.vertices)) {
        return BadPly(absl::StrCat("face ", f, " refers to vertex ", idx, " of ", l.vertices));
      }
      mesh->triangles[static_cast<size_t>(f)][k] = static_cast<int>(idx);
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<core::TriangleMesh> ParsePlyMesh(absl::string_view bytes, uint32_t max_vertices,
                                                uint32_t max_faces) {
  const size_t end = bytes.find(kPlyEndHeader);
  if (bytes.substr(0, 4) != "ply\n" && bytes.substr(0, 5) != "ply\r\n") {
    return BadPly("not a PLY file (no 'ply' magic line)");
  }
  if (end == absl::string_view::npos) return BadPly("no end_header line");
  PlyLayout layout;
  if (absl::Status s = ParsePlyHeader(bytes.substr(0, end), &layout); !s.ok()) return s;
  if (absl::Status s = CheckPlyLayout(layout, max_vertices, max_faces); !s.ok()) return s;
  PlyBody body(bytes.substr(end + kPlyEndHeader.size()), layout.format == "ascii");
  core::TriangleMesh mesh;
  if (absl::Status s = ReadPlyVertices(layout, &body, &mesh); !s.ok()) return s;
  if (absl::Status s = ReadPlyFaces(layout, &body, &mesh); !s.ok()) return s;
  return mesh;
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
    absl::StatusOr<core::TriangleMesh> mesh = ParsePlyMesh(*ply, 5'000'000, 5'000'000);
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
