// VRML 2.0 scene writer (docs/export.md).
#include <Eigen/Geometry>
#include <cctype>
#include <cstdio>
#include <filesystem>
#include <set>

#include "absl/strings/str_cat.h"
#include "export/internal.h"

namespace hybridmap::exports::internal {
namespace {
namespace fs = std::filesystem;

// A VRML DEF name: letters, digits and '_' only, never starting with a digit.
std::string DefName(const std::string& prefix, const std::string& raw) {
  std::string out = prefix;
  for (char c : raw) out += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
  return out;
}

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.5g", v);
  return buf;
}

std::string Vec(const Eigen::Vector3f& v) {
  return absl::StrCat(Num(v.x()), " ", Num(v.y()), " ", Num(v.z()));
}

std::string Appearance(const Eigen::Vector3f& rgb, bool emissive) {
  // Points are unlit in VRML: an emissive colour makes them visible.
  return absl::StrCat("appearance Appearance { material Material { diffuseColor ", Vec(rgb),
                      emissive ? absl::StrCat(" emissiveColor ", Vec(rgb)) : std::string(), " } }");
}

void PointSet(const std::vector<Eigen::Vector3f>& pts, const Eigen::Vector3f& rgb,
              const std::string& def, std::string* out) {
  absl::StrAppend(out, "    DEF ", def, " Shape {\n      ", Appearance(rgb, true),
                  "\n      geometry PointSet { coord Coordinate { point [\n");
  for (const Eigen::Vector3f& p : pts) absl::StrAppend(out, "        ", Vec(p), ",\n");
  absl::StrAppend(out, "      ] } }\n    }\n");
}

void FaceSet(const core::TriangleMesh& m, const Eigen::Vector3f& rgb, const std::string& def,
             std::string* out) {
  absl::StrAppend(
      out, "    DEF ", def, " Shape {\n      ", Appearance(rgb, false),
      "\n      geometry IndexedFaceSet {\n        solid FALSE\n        creaseAngle 0.5\n"
      "        coord Coordinate { point [\n");
  for (const Eigen::Vector3f& v : m.vertices) absl::StrAppend(out, "          ", Vec(v), ",\n");
  absl::StrAppend(out, "        ] }\n        coordIndex [\n");
  for (const Eigen::Vector3i& t : m.triangles) {
    absl::StrAppend(out, "          ", t[0], ", ", t[1], ", ", t[2], ", -1,\n");
  }
  absl::StrAppend(out, "        ]\n      }\n    }\n");
}

// Copies a model's VRML file into models_dir as <model id>.wrl and lists it in `result`.
absl::Status CopyModel(const std::string& from, const std::string& models_dir,
                       const std::string& model_id, ExportResult* result) {
  std::error_code ec;
  fs::create_directories(models_dir, ec);
  const std::string target = (fs::path(models_dir) / (model_id + ".wrl")).string();
  fs::copy_file(from, target, fs::copy_options::overwrite_existing, ec);
  if (ec) {
    return absl::FailedPreconditionError(
        absl::StrCat("cannot copy ", from, " to ", target, ": ", ec.message()));
  }
  result->files.push_back({target, fs::file_size(target)});
  return absl::OkStatus();
}

// Objects: Transform { Inline <models dir>/<model>.wrl } when the model has a VRML file,
// otherwise the model mesh (or the object's box) inlined as an IndexedFaceSet.
absl::Status AppendObjects(const core::HybridMap& map, const ModelLibrary& library,
                           const std::string& out_path, ExportResult* result, std::string* out) {
  const std::string models_dir = SideDir(out_path, "models");
  const std::string models_rel = SideDirName(out_path, "models");
  std::set<std::string> copied;
  absl::StrAppend(out, "DEF objects Group { children [\n");
  for (const auto& o : map.objects) {
    const Eigen::AngleAxisd aa(o.pose.rotation.normalized());
    const Eigen::Vector3d axis = aa.angle() == 0.0 ? Eigen::Vector3d::UnitZ() : aa.axis();
    absl::StrAppend(out, "  DEF ", DefName("object_", o.id), " Transform {\n    translation ",
                    Vec(o.pose.translation.cast<float>()), "\n    rotation ",
                    Vec(axis.cast<float>()), " ", Num(aa.angle()), "\n    children [\n");
    auto it = library.find(o.model_id);
    if (it != library.end() && !it->second.vrml_path.empty()) {
      if (copied.insert(o.model_id).second) {
        if (absl::Status s = CopyModel(it->second.vrml_path, models_dir, o.model_id, result);
            !s.ok()) {
          return s;
        }
      }
      absl::StrAppend(out, "      Inline { url \"", models_rel, "/", o.model_id, ".wrl\" }\n");
    } else {
      const bool have_mesh = it != library.end() && !it->second.mesh.triangles.empty();
      if (!have_mesh) result->objects_without_model.push_back(o.id);
      FaceSet(have_mesh ? it->second.mesh : BoxMesh(o.size), kObjectColour, DefName("model_", o.id),
              out);
    }
    absl::StrAppend(out, "    ]\n  }\n");
  }
  absl::StrAppend(out, "] }\n");
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<ExportResult> WriteVrml(const core::HybridMap& map, const ModelLibrary& library,
                                       const std::string& out_path, const ExportOptions& options) {
  ExportResult result;
  result.files.push_back({out_path, 0});
  std::string out =
      absl::StrCat("#VRML V2.0 utf8\n# hybridmap map '", options.map_name, "' version ",
                   options.version, "; map frame, metres, z up (docs/export.md)\n");
  absl::StrAppend(&out, "WorldInfo { title \"hybridmap ", options.map_name, " v", options.version,
                  "\" info [ \"planes ", map.planes.size(), "\" \"objects ", map.objects.size(),
                  "\" \"meshes ", map.meshes.size(), "\" ] }\n");

  absl::StrAppend(&out, "DEF structure Group { children [\n");
  for (const auto& p : map.planes) {
    if (p.inliers.empty()) continue;
    PointSet(p.inliers, PlaneColour(p.kind), absl::StrCat("plane_", p.id), &out);
  }
  absl::StrAppend(&out, "] }\n");
  if (absl::Status s = AppendObjects(map, library, out_path, &result, &out); !s.ok()) return s;

  absl::StrAppend(&out, "DEF meshes Group { children [\n");
  for (const auto& m : map.meshes) {
    if (!m.triangles.empty()) FaceSet(m, kMeshColour, absl::StrCat("mesh_", m.id), &out);
  }
  absl::StrAppend(&out, "] }\n");
  if (options.include_clusters) {
    absl::StrAppend(&out, "DEF clusters Group { children [\n");
    for (const auto& c : map.clusters) {
      if (!c.points.empty())
        PointSet(c.points, kClusterColour, absl::StrCat("cluster_", c.id), &out);
    }
    absl::StrAppend(&out, "] }\n");
  }
  if (absl::Status s = WriteFile(out_path, out); !s.ok()) return s;
  result.files[0].bytes = out.size();
  return result;
}

}  // namespace hybridmap::exports::internal
