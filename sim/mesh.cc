#include "sim/mesh.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>

#include "absl/strings/str_cat.h"
#include "core/file_io.h"
#include "core/ply_mesh.h"

namespace hybridmap::sim {
namespace {

constexpr double kTwoPi = 6.283185307179586;

void AddQuad(int a, int b, int c, int d, TriangleMesh* mesh) {
  mesh->triangles.emplace_back(a, b, c);
  mesh->triangles.emplace_back(a, c, d);
}

}  // namespace

void TriangleMesh::Append(const TriangleMesh& other, const Eigen::Isometry3f& transform) {
  const int offset = static_cast<int>(vertices.size());
  vertices.reserve(vertices.size() + other.vertices.size());
  for (const Eigen::Vector3f& v : other.vertices) vertices.push_back(transform * v);
  triangles.reserve(triangles.size() + other.triangles.size());
  for (const Eigen::Vector3i& t : other.triangles) {
    triangles.push_back(t + Eigen::Vector3i::Constant(offset));
  }
}

void TriangleMesh::AddBox(const Eigen::Vector3f& min, const Eigen::Vector3f& max) {
  const int o = static_cast<int>(vertices.size());
  for (int i = 0; i < 8; ++i) {
    vertices.emplace_back((i & 1) ? max.x() : min.x(), (i & 2) ? max.y() : min.y(),
                          (i & 4) ? max.z() : min.z());
  }
  AddQuad(o + 0, o + 2, o + 3, o + 1, this);  // -z
  AddQuad(o + 4, o + 5, o + 7, o + 6, this);  // +z
  AddQuad(o + 0, o + 1, o + 5, o + 4, this);  // -y
  AddQuad(o + 2, o + 6, o + 7, o + 3, this);  // +y
  AddQuad(o + 0, o + 4, o + 6, o + 2, this);  // -x
  AddQuad(o + 1, o + 3, o + 7, o + 5, this);  // +x
}

void TriangleMesh::AddCylinder(const Eigen::Vector3f& base_centre, float radius, float height,
                               int sides) {
  const int o = static_cast<int>(vertices.size());
  for (int i = 0; i < sides; ++i) {
    const double a = kTwoPi * i / sides;
    const Eigen::Vector3f rim(static_cast<float>(radius * std::cos(a)),
                              static_cast<float>(radius * std::sin(a)), 0.0f);
    vertices.push_back(base_centre + rim);
    vertices.push_back(base_centre + rim + Eigen::Vector3f(0, 0, height));
  }
  const int bottom = static_cast<int>(vertices.size());
  vertices.push_back(base_centre);
  vertices.push_back(base_centre + Eigen::Vector3f(0, 0, height));
  for (int i = 0; i < sides; ++i) {
    const int j = (i + 1) % sides;
    AddQuad(o + 2 * i, o + 2 * j, o + 2 * j + 1, o + 2 * i + 1, this);
    triangles.emplace_back(bottom, o + 2 * j, o + 2 * i);
    triangles.emplace_back(bottom + 1, o + 2 * i + 1, o + 2 * j + 1);
  }
}

Eigen::AlignedBox3f MeshBounds(const TriangleMesh& mesh) {
  Eigen::AlignedBox3f box;  // empty
  for (const Eigen::Vector3i& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) box.extend(mesh.vertices[t[k]]);
  }
  return box;
}

absl::Status FitToBox(const Eigen::Vector3f& size, TriangleMesh* mesh) {
  const Eigen::AlignedBox3f box = MeshBounds(*mesh);
  if (box.isEmpty()) return absl::InvalidArgumentError("FitToBox: empty mesh");
  const Eigen::Vector3f extent = box.sizes();
  if ((extent.array() <= 0.0f).any() || (size.array() <= 0.0f).any()) {
    return absl::InvalidArgumentError(
        absl::StrCat("FitToBox: degenerate extent ", extent.x(), " x ", extent.y(), " x ",
                     extent.z(), " or target ", size.x(), " x ", size.y(), " x ", size.z()));
  }
  const Eigen::Vector3f scale = size.cwiseQuotient(extent);
  const Eigen::Vector3f target_min(-0.5f * size.x(), -0.5f * size.y(), 0.0f);
  for (Eigen::Vector3f& v : mesh->vertices) {
    v = target_min + (v - box.min()).cwiseProduct(scale);
  }
  return absl::OkStatus();
}

TriangleMesh SimplifyByClustering(const TriangleMesh& mesh, float cell_m) {
  const Eigen::AlignedBox3f box = MeshBounds(mesh);
  TriangleMesh out;
  if (box.isEmpty() || cell_m <= 0.0f) return mesh;
  std::map<std::array<int, 3>, int> cluster_of_cell;  // ordered: reproducible
  std::vector<int> cluster_of_vertex(mesh.vertices.size(), -1);
  std::vector<Eigen::Vector3d> sums;
  std::vector<int> counts;
  auto cluster = [&](int vi) {
    if (cluster_of_vertex[vi] >= 0) return cluster_of_vertex[vi];
    const Eigen::Vector3f rel = (mesh.vertices[vi] - box.min()) / cell_m;
    const std::array<int, 3> key = {static_cast<int>(std::floor(rel.x())),
                                    static_cast<int>(std::floor(rel.y())),
                                    static_cast<int>(std::floor(rel.z()))};
    auto [it, inserted] = cluster_of_cell.emplace(key, static_cast<int>(sums.size()));
    if (inserted) {
      sums.emplace_back(Eigen::Vector3d::Zero());
      counts.push_back(0);
    }
    sums[it->second] += mesh.vertices[vi].cast<double>();
    ++counts[it->second];
    cluster_of_vertex[vi] = it->second;
    return it->second;
  };
  std::vector<Eigen::Vector3i> mapped;
  mapped.reserve(mesh.triangles.size());
  for (const Eigen::Vector3i& t : mesh.triangles) {
    mapped.emplace_back(cluster(t[0]), cluster(t[1]), cluster(t[2]));
  }
  std::set<std::array<int, 3>> seen;
  std::vector<int> new_index(sums.size(), -1);
  for (const Eigen::Vector3i& t : mapped) {
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) continue;
    std::array<int, 3> key = {t[0], t[1], t[2]};
    std::sort(key.begin(), key.end());
    if (!seen.insert(key).second) continue;
    Eigen::Vector3i nt;
    for (int k = 0; k < 3; ++k) {
      int& ni = new_index[t[k]];
      if (ni < 0) {
        ni = static_cast<int>(out.vertices.size());
        out.vertices.push_back((sums[t[k]] / counts[t[k]]).cast<float>());
      }
      nt[k] = ni;
    }
    out.triangles.push_back(nt);
  }
  return out;
}

absl::Status WritePlyMesh(const std::string& path, const TriangleMesh& mesh,
                          const std::vector<std::string>& comments) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return absl::InternalError(absl::StrCat("cannot open ", path, " for writing"));
  out << "ply\nformat binary_little_endian 1.0\n";
  for (const std::string& c : comments) out << "comment " << c << "\n";
  out << "element vertex " << mesh.vertices.size() << "\n"
      << "property float x\nproperty float y\nproperty float z\n"
      << "element face " << mesh.triangles.size() << "\n"
      << "property list uchar int vertex_indices\nend_header\n";
  static_assert(sizeof(float) == 4 && sizeof(int32_t) == 4, "PLY needs 32-bit float/int");
  for (const Eigen::Vector3f& v : mesh.vertices) {
    out.write(reinterpret_cast<const char*>(v.data()), 3 * sizeof(float));
  }
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const unsigned char n = 3;
    const int32_t idx[3] = {t[0], t[1], t[2]};
    out.put(static_cast<char>(n));
    out.write(reinterpret_cast<const char*>(idx), sizeof(idx));
  }
  if (!out.good()) return absl::InternalError(absl::StrCat("write failed: ", path));
  return absl::OkStatus();
}

namespace {

// A library model's mesh: far more than any model of the furniture library holds.
constexpr uint32_t kMaxPlyVertices = 5'000'000;
constexpr uint32_t kMaxPlyFaces = 5'000'000;

}  // namespace

absl::StatusOr<TriangleMesh> ReadPlyMesh(const std::string& path) {
  absl::StatusOr<std::string> bytes = core::ReadFile(path);
  if (!bytes.ok()) return absl::NotFoundError(absl::StrCat("cannot open mesh ", path));
  absl::StatusOr<core::TriangleMesh> parsed =
      core::ParsePlyMesh(*bytes, kMaxPlyVertices, kMaxPlyFaces);
  if (!parsed.ok()) {
    return absl::Status(parsed.status().code(),
                        absl::StrCat(path, ": ", parsed.status().message()));
  }
  TriangleMesh mesh;
  mesh.vertices = std::move(parsed->vertices);
  mesh.triangles = std::move(parsed->triangles);
  return mesh;
}

absl::Status WriteVrmlMesh(const std::string& path, const TriangleMesh& mesh,
                           const Eigen::Vector3f& rgb, const std::vector<std::string>& comments) {
  std::ofstream out(path, std::ios::trunc);
  if (!out) return absl::InternalError(absl::StrCat("cannot open ", path, " for writing"));
  char buf[96];
  out << "#VRML V2.0 utf8\n";
  for (const std::string& c : comments) out << "# " << c << "\n";
  std::snprintf(buf, sizeof(buf), "%.3f %.3f %.3f", static_cast<double>(rgb.x()),
                static_cast<double>(rgb.y()), static_cast<double>(rgb.z()));
  out << "Shape {\n  appearance Appearance { material Material { diffuseColor " << buf
      << " } }\n  geometry IndexedFaceSet {\n    solid FALSE\n    creaseAngle 0.5\n"
      << "    coord Coordinate { point [\n";
  for (const Eigen::Vector3f& v : mesh.vertices) {
    std::snprintf(buf, sizeof(buf), "      %.3f %.3f %.3f,\n", static_cast<double>(v.x()),
                  static_cast<double>(v.y()), static_cast<double>(v.z()));
    out << buf;
  }
  out << "    ] }\n    coordIndex [\n";
  for (const Eigen::Vector3i& t : mesh.triangles) {
    std::snprintf(buf, sizeof(buf), "      %d, %d, %d, -1,\n", t[0], t[1], t[2]);
    out << buf;
  }
  out << "    ]\n  }\n}\n";
  if (!out.good()) return absl::InternalError(absl::StrCat("write failed: ", path));
  return absl::OkStatus();
}

}  // namespace hybridmap::sim
