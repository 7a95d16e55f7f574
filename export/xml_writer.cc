// The scene manifest (docs/export.md): one XML file naming the layers, their side files, the
// plane records and the object poses.
#include <cstdio>
#include <filesystem>
#include <set>

#include "absl/strings/str_cat.h"
#include "export/internal.h"

namespace hybridmap::exports::internal {
namespace {
namespace fs = std::filesystem;

std::string Escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&apos;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// Round-trips a double exactly.
std::string D(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

absl::Status CopyInto(const std::string& from, const std::string& dir, const std::string& name,
                      ExportResult* result) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  const std::string target = (fs::path(dir) / name).string();
  fs::copy_file(from, target, fs::copy_options::overwrite_existing, ec);
  if (ec) {
    return absl::FailedPreconditionError(
        absl::StrCat("cannot copy ", from, " to ", target, ": ", ec.message()));
  }
  result->files.push_back({target, fs::file_size(target)});
  return absl::OkStatus();
}

// The side files in `dir`: structure.pcd, every plane's inliers coloured by kind, planes one
// after the other; meshes.ply, every mesh, one after the other. Returns the structure's points.
absl::StatusOr<size_t> WriteSideFiles(const core::HybridMap& map, const std::string& dir,
                                      const std::string& header, ExportResult* result) {
  ColouredGeometry structure;
  for (const auto& p : map.planes) structure.Add(p.inliers, PlaneColour(p.kind));
  std::string bytes = EncodePcd(structure, header + " structure");
  if (absl::Status s = WriteFile(dir + "/structure.pcd", bytes); !s.ok()) return s;
  result->files.push_back({dir + "/structure.pcd", bytes.size()});
  ColouredGeometry meshes;
  for (const auto& m : map.meshes) meshes.AddMesh(m, kMeshColour);
  bytes = EncodePly(meshes, header + " meshes", true);
  if (absl::Status s = WriteFile(dir + "/meshes.ply", bytes); !s.ok()) return s;
  result->files.push_back({dir + "/meshes.ply", bytes.size()});
  return structure.points.size();
}

// <hybridmap_scene ...> and its <layers>; `rel`: the side directory relative to the manifest.
void AppendSceneHeader(const core::HybridMap& map, const ExportOptions& options,
                       const std::string& rel, size_t structure_points, std::string* x) {
  size_t total_triangles = 0;
  for (const auto& m : map.meshes) total_triangles += m.triangles.size();
  absl::StrAppend(x, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
  absl::StrAppend(x, "<hybridmap_scene format=\"hybridmap.scene\" format_version=\"1\" map=\"",
                  Escape(options.map_name), "\" version=\"", options.version,
                  "\" frame=\"map\" units=\"m\" up=\"+z\">\n  <layers>\n");
  absl::StrAppend(x, "    <layer name=\"structure\" planes=\"", map.planes.size(), "\" points=\"",
                  structure_points, "\" file=\"", rel, "/structure.pcd\" format=\"pcd\"/>\n");
  absl::StrAppend(x, "    <layer name=\"objects\" count=\"", map.objects.size(), "\"/>\n");
  absl::StrAppend(x, "    <layer name=\"meshes\" count=\"", map.meshes.size(), "\" triangles=\"",
                  total_triangles, "\" file=\"", rel, "/meshes.ply\" format=\"ply\"/>\n");
  absl::StrAppend(x, "  </layers>\n");
}

// <structure>: a <plane> per plane, its inliers at first_point in structure.pcd.
void AppendPlanes(const core::HybridMap& map, std::string* x) {
  absl::StrAppend(x, "  <structure>\n");
  size_t first_point = 0;
  for (const auto& p : map.planes) {
    absl::StrAppend(x, "    <plane id=\"", p.id, "\" kind=\"", PlaneKindName(p.kind), "\" a=\"",
                    D(p.coefficients[0]), "\" b=\"", D(p.coefficients[1]), "\" c=\"",
                    D(p.coefficients[2]), "\" d=\"", D(p.coefficients[3]), "\" first_point=\"",
                    first_point, "\" points=\"", p.inliers.size(), "\">\n      <outline>");
    for (size_t i = 0; i < p.outline.size(); ++i) {
      absl::StrAppend(x, i ? ", " : "", D(p.outline[i].x()), " ", D(p.outline[i].y()), " ",
                      D(p.outline[i].z()));
    }
    absl::StrAppend(x, "</outline>\n    </plane>\n");
    first_point += p.inliers.size();
  }
  absl::StrAppend(x, "  </structure>\n");
}

// <objects>: an <object> per object; a model with a VRML file is copied to dir/models once and
// referenced, the others listed in result->objects_without_model.
absl::Status AppendObjects(const core::HybridMap& map, const ModelLibrary& library,
                           const std::string& dir, const std::string& rel, ExportResult* result,
                           std::string* x) {
  absl::StrAppend(x, "  <objects>\n");
  std::set<std::string> copied;
  for (const auto& o : map.objects) {
    const Eigen::Quaterniond& q = o.pose.rotation;
    absl::StrAppend(x, "    <object id=\"", Escape(o.id), "\" model_id=\"", Escape(o.model_id),
                    "\" class=\"", Escape(o.class_name), "\" confidence=\"", D(o.confidence),
                    "\" cluster_id=\"", o.cluster_id, "\">\n");
    absl::StrAppend(x, "      <position x=\"", D(o.pose.translation.x()), "\" y=\"",
                    D(o.pose.translation.y()), "\" z=\"", D(o.pose.translation.z()), "\"/>\n");
    absl::StrAppend(x, "      <orientation qx=\"", D(q.x()), "\" qy=\"", D(q.y()), "\" qz=\"",
                    D(q.z()), "\" qw=\"", D(q.w()), "\"/>\n");
    absl::StrAppend(x, "      <size x=\"", D(o.size.x()), "\" y=\"", D(o.size.y()), "\" z=\"",
                    D(o.size.z()), "\"/>\n");
    auto it = library.find(o.model_id);
    if (it != library.end() && !it->second.vrml_path.empty()) {
      if (copied.insert(o.model_id).second) {
        if (absl::Status s =
                CopyInto(it->second.vrml_path, dir + "/models", o.model_id + ".wrl", result);
            !s.ok()) {
          return s;
        }
      }
      absl::StrAppend(x, "      <model vrml=\"", rel, "/models/", Escape(o.model_id), ".wrl\"/>\n");
    } else {
      result->objects_without_model.push_back(o.id);
    }
    absl::StrAppend(x, "    </object>\n");
  }
  absl::StrAppend(x, "  </objects>\n");
  return absl::OkStatus();
}

// <meshes>: a <mesh> per mesh, its triangles at first_triangle in meshes.ply.
void AppendMeshes(const core::HybridMap& map, std::string* x) {
  absl::StrAppend(x, "  <meshes>\n");
  size_t first_triangle = 0;
  for (const auto& m : map.meshes) {
    absl::StrAppend(x, "    <mesh id=\"", m.id, "\" cluster_id=\"", m.cluster_id, "\" vertices=\"",
                    m.vertices.size(), "\" triangles=\"", m.triangles.size(),
                    "\" first_triangle=\"", first_triangle, "\"/>\n");
    first_triangle += m.triangles.size();
  }
  absl::StrAppend(x, "  </meshes>\n");
}

}  // namespace

absl::StatusOr<ExportResult> WriteXml(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options) {
  ExportResult result;
  result.files.push_back({out_path, 0});
  const std::string dir = SideDir(out_path, "files");
  const std::string rel = SideDirName(out_path, "files");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec)
    return absl::FailedPreconditionError(absl::StrCat("cannot create ", dir, ": ", ec.message()));
  const std::string header =
      absl::StrCat("hybridmap map '", options.map_name, "' version ", options.version);
  absl::StatusOr<size_t> structure_points = WriteSideFiles(map, dir, header, &result);
  if (!structure_points.ok()) return structure_points.status();

  std::string x;
  AppendSceneHeader(map, options, rel, *structure_points, &x);
  AppendPlanes(map, &x);
  if (absl::Status s = AppendObjects(map, library, dir, rel, &result, &x); !s.ok()) return s;
  AppendMeshes(map, &x);
  absl::StrAppend(&x, "</hybridmap_scene>\n");
  if (absl::Status s = WriteFile(out_path, x); !s.ok()) return s;
  result.files[0].bytes = x.size();
  return result;
}

}  // namespace hybridmap::exports::internal
