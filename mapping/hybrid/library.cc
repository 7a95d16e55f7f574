// The recognition library: models, their surface samples and their VFH view signatures.
#include <pcl/PolygonMesh.h>
#include <pcl/conversions.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "mapping/geometry/voxel.h"
#include "mapping/hybrid/internal.h"

namespace hybridmap::mapping {
namespace internal {

Points SampleSurface(const ModelMesh& mesh, double spacing_m) {
  core::PointCloud dense;
  const double cell_area = spacing_m * spacing_m / 4;
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const double area = 0.5 * (b - a).cross(c - a).norm();
    const int m = std::max(1, static_cast<int>(std::ceil(std::sqrt(area / cell_area))));
    // Centroids of the m² sub-triangles of a regular subdivision.
    for (int i = 0; i < m; ++i) {
      for (int j = 0; j < m - i; ++j) {
        const float u = (i + 1.0f / 3) / m, v = (j + 1.0f / 3) / m;
        dense.points.push_back(a + u * (b - a) + v * (c - a));
        if (i + j + 1 < m) {
          const float u2 = (i + 2.0f / 3) / m, v2 = (j + 2.0f / 3) / m;
          dense.points.push_back(a + u2 * (b - a) + v2 * (c - a));
        }
      }
    }
  }
  return VoxelDownsample(dense, spacing_m).points;
}

Points VisibleFrom(const Points& samples, const Eigen::Vector3f& viewpoint, double pixel_rad) {
  Points out;
  for (int i : VisibleIndices(samples, viewpoint, pixel_rad)) out.push_back(samples[i]);
  return out;
}

std::vector<int> VisibleIndices(const Points& samples, const Eigen::Vector3f& viewpoint,
                                double pixel_rad) {
  // Spherical z-buffer around the viewpoint: a sample is visible when it is within a depth
  // tolerance of the nearest sample of its pixel.
  constexpr float kDepthToleranceM = 0.03f;
  std::unordered_map<int64_t, float> nearest;
  std::vector<int64_t> keys(samples.size());
  std::vector<float> depth(samples.size());
  for (size_t i = 0; i < samples.size(); ++i) {
    const Eigen::Vector3f r = samples[i] - viewpoint;
    const float range = r.norm();
    const double az = std::atan2(r.y(), r.x());
    const double el = std::asin(std::clamp(r.z() / range, -1.0f, 1.0f));
    const int64_t u = static_cast<int64_t>(std::floor(az / pixel_rad));
    const int64_t v = static_cast<int64_t>(std::floor(el / pixel_rad));
    keys[i] = (u << 32) ^ (v & 0xffffffff);
    depth[i] = range;
    auto [it, inserted] = nearest.try_emplace(keys[i], range);
    if (!inserted) it->second = std::min(it->second, range);
  }
  std::vector<int> out;
  for (size_t i = 0; i < samples.size(); ++i) {
    if (depth[i] <= nearest[keys[i]] + kDepthToleranceM) out.push_back(static_cast<int>(i));
  }
  return out;
}

namespace {

std::vector<Eigen::Vector3f> Viewpoints(const ModelMesh& mesh, const SignatureOptions& o) {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e9f), hi = -lo;
  for (const Eigen::Vector3f& v : mesh.vertices) {
    lo = lo.cwiseMin(v);
    hi = hi.cwiseMax(v);
  }
  const Eigen::Vector3f centre = 0.5f * (lo + hi);
  std::vector<Eigen::Vector3f> views;
  for (double el : o.elevations_rad) {
    for (int a = 0; a < o.azimuth_steps; ++a) {
      const double az = 2 * M_PI * a / o.azimuth_steps;
      views.push_back(centre + static_cast<float>(o.view_distance_m) *
                                   Eigen::Vector3f(std::cos(el) * std::cos(az),
                                                   std::cos(el) * std::sin(az), std::sin(el)));
    }
  }
  return views;
}

// Samples seen from at least one viewpoint: what a scanner can ever see of the model.
Points ExteriorSamples(const Points& samples, const std::vector<Eigen::Vector3f>& views,
                       const SignatureOptions& o, std::vector<Points>* per_view) {
  core::PointCloud all;
  for (const Eigen::Vector3f& view : views) {
    const double pixel = 1.5 * o.sample_spacing_m / o.view_distance_m;
    Points visible = VisibleFrom(samples, view, pixel);
    all.points.insert(all.points.end(), visible.begin(), visible.end());
    if (per_view) per_view->push_back(std::move(visible));
  }
  return VoxelDownsample(all, o.sample_spacing_m).points;
}

VfhSignature SignatureOf(const Points& points, const Eigen::Vector3f& viewpoint, double leaf_m,
                         double normal_radius_m) {
  core::PointCloud cloud;
  cloud.points = points;
  Points down = VoxelDownsample(cloud, leaf_m).points;
  Points normals = EstimateNormals(down, normal_radius_m);
  Points kept, kept_normals;
  for (size_t i = 0; i < down.size(); ++i) {
    if (!std::isfinite(normals[i].x())) continue;
    kept.push_back(down[i]);
    kept_normals.push_back(normals[i]);
  }
  return ComputeVfh(kept, kept_normals, viewpoint);
}

absl::StatusOr<ModelMesh> ReadMeshPly(const std::string& path) {
  if (!std::filesystem::exists(path)) {
    return absl::NotFoundError(absl::StrCat("model mesh ", path, " does not exist"));
  }
  pcl::PolygonMesh polygon_mesh;
  pcl::PLYReader reader;
  if (reader.read(path, polygon_mesh) < 0) {
    return absl::InvalidArgumentError(absl::StrCat("model mesh ", path, " is not a readable PLY"));
  }
  pcl::PointCloud<pcl::PointXYZ> vertices;
  pcl::fromPCLPointCloud2(polygon_mesh.cloud, vertices);
  ModelMesh mesh;
  for (const pcl::PointXYZ& p : vertices) mesh.vertices.push_back(p.getVector3fMap());
  for (const pcl::Vertices& poly : polygon_mesh.polygons) {
    // Fan-triangulate polygons; indices are checked below.
    for (size_t k = 2; k < poly.vertices.size(); ++k) {
      mesh.triangles.emplace_back(poly.vertices[0], poly.vertices[k - 1], poly.vertices[k]);
    }
  }
  for (const Eigen::Vector3i& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      if (t[k] < 0 || t[k] >= static_cast<int>(mesh.vertices.size())) {
        return absl::InvalidArgumentError(
            absl::StrCat("model mesh ", path, ": face index ", t[k], " out of range"));
      }
    }
  }
  return mesh;
}

}  // namespace
}  // namespace internal

using internal::Points;

absl::StatusOr<std::vector<VfhSignature>> ComputeViewSignatures(const ModelMesh& mesh,
                                                                const SignatureOptions& o) {
  if (mesh.triangles.empty()) {
    return absl::InvalidArgumentError("model mesh has no triangles");
  }
  if (o.azimuth_steps < 1 || o.elevations_rad.empty() || !(o.sample_spacing_m > 0) ||
      !(o.leaf_m > 0) || !(o.normal_radius_m > 0) || !(o.view_distance_m > 0)) {
    return absl::InvalidArgumentError("signature options: steps, spacing, leaf, radius > 0");
  }
  const Points samples = internal::SampleSurface(mesh, o.sample_spacing_m);
  const std::vector<Eigen::Vector3f> views = internal::Viewpoints(mesh, o);
  std::vector<Points> per_view;
  const Points exterior = internal::ExteriorSamples(samples, views, o, &per_view);
  std::vector<VfhSignature> out;
  for (size_t v = 0; v < views.size(); ++v) {
    out.push_back(internal::SignatureOf(per_view[v], views[v], o.leaf_m, o.normal_radius_m));
  }
  // All around (a cluster seen from several stops), viewed from above the centre.
  Eigen::Vector3f centre = Eigen::Vector3f::Zero();
  for (const Eigen::Vector3f& p : exterior) centre += p;
  centre /= std::max<size_t>(1, exterior.size());
  out.push_back(internal::SignatureOf(exterior, centre + Eigen::Vector3f(0, 0, 3), o.leaf_m,
                                      o.normal_radius_m));
  return out;
}

absl::Status WriteSignatureFile(const std::string& path,
                                const std::vector<VfhSignature>& signatures) {
  std::string text = absl::StrFormat("hybridmap.vfh %d %d %d\n", kSignatureFormatVersion,
                                     signatures.size(), kVfhBins);
  for (const VfhSignature& s : signatures) {
    for (int b = 0; b < kVfhBins; ++b) {
      absl::StrAppend(&text, b ? " " : "", absl::StrFormat("%.6g", s[b]));
    }
    text += "\n";
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

absl::StatusOr<std::vector<VfhSignature>> ReadSignatureFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("signature file ", path, " does not exist"));
  std::string magic;
  int version = 0, bins = 0;
  long count = -1;
  in >> magic >> version >> count >> bins;
  if (!in || magic != "hybridmap.vfh" || version != kSignatureFormatVersion || bins != kVfhBins ||
      count < 0 || count > 100000) {
    return absl::InvalidArgumentError(
        absl::StrFormat("signature file %s: expected header 'hybridmap.vfh %d <count> %d'", path,
                        kSignatureFormatVersion, kVfhBins));
  }
  std::vector<VfhSignature> out(count);
  for (VfhSignature& s : out) {
    for (float& v : s) in >> v;
  }
  if (!in) {
    return absl::InvalidArgumentError(
        absl::StrFormat("signature file %s: truncated (expected %d signatures)", path, count));
  }
  return out;
}

absl::StatusOr<RecognitionLibrary> RecognitionLibrary::Load(const std::string& models_dir) {
  namespace fs = std::filesystem;
  const fs::path index_path = fs::path(models_dir) / "library.json";
  std::ifstream in(index_path);
  if (!in) return absl::NotFoundError(absl::StrCat("no library index ", index_path.string()));
  nlohmann::json index;
  try {
    index = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(index_path.string(), ": ", e.what()));
  }
  RecognitionLibrary library;
  try {
    for (const nlohmann::json& m : index.at("models")) {
      if (!m.at("in_library").get<bool>()) continue;
      const std::string id = m.at("id").get<std::string>();
      const fs::path base = fs::path(models_dir) / m.at("path").get<std::string>();
      const std::string mesh_path = (base.parent_path() / m.at("mesh").get<std::string>()).string();
      absl::StatusOr<ModelMesh> mesh = internal::ReadMeshPly(mesh_path);
      if (!mesh.ok()) return mesh.status();
      RecognitionModel model;
      model.id = id;
      model.class_name = m.at("class").get<std::string>();
      model.mesh_path = mesh_path;
      const std::string vfh_path = base.string() + ".vfh";
      if (fs::exists(vfh_path)) {
        absl::StatusOr<std::vector<VfhSignature>> s = ReadSignatureFile(vfh_path);
        if (!s.ok()) return s.status();
        model.signatures = *std::move(s);
      }
      if (absl::Status s = library.AddModelWithSignatures(std::move(model), *mesh); !s.ok()) {
        return s;
      }
    }
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(index_path.string(), ": ", e.what()));
  }
  return library;
}

absl::Status RecognitionLibrary::AddModelFromMeshFile(const std::string& id,
                                                      const std::string& class_name,
                                                      const std::string& mesh_path) {
  absl::StatusOr<ModelMesh> mesh = internal::ReadMeshPly(mesh_path);
  if (!mesh.ok()) return mesh.status();
  return AddModel(id, class_name, *mesh, mesh_path);
}

absl::Status RecognitionLibrary::AddModel(const std::string& id, const std::string& class_name,
                                          const ModelMesh& mesh, const std::string& mesh_path) {
  RecognitionModel model;
  model.id = id;
  model.class_name = class_name;
  model.mesh_path = mesh_path;
  return AddModelWithSignatures(std::move(model), mesh);
}

absl::Status RecognitionLibrary::AddModelWithSignatures(RecognitionModel model,
                                                        const ModelMesh& mesh) {
  if (model.id.empty()) return absl::InvalidArgumentError("model id is empty");
  if (Find(model.id) != nullptr) {
    return absl::InvalidArgumentError(absl::StrCat("model id '", model.id, "' already exists"));
  }
  if (mesh.triangles.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("model '", model.id, "' has no triangles"));
  }
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e9f), hi = -lo;
  for (const Eigen::Vector3i& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      lo = lo.cwiseMin(mesh.vertices[t[k]]);
      hi = hi.cwiseMax(mesh.vertices[t[k]]);
    }
  }
  if (!lo.allFinite() || !hi.allFinite() || (hi - lo).minCoeff() <= 0 ||
      (hi - lo).maxCoeff() > 50) {
    return absl::InvalidArgumentError(
        absl::StrCat("model '", model.id, "': mesh bounds must be finite, 0 < extent <= 50 m"));
  }
  model.size_m = hi - lo;
  model.bounds_min = lo;
  model.bounds_max = hi;
  const SignatureOptions o;
  if (model.signatures.empty()) {
    absl::StatusOr<std::vector<VfhSignature>> s = ComputeViewSignatures(mesh, o);
    if (!s.ok()) return s.status();
    model.signatures = *std::move(s);
  }
  const Points samples = internal::SampleSurface(mesh, o.sample_spacing_m);
  model.surface_points =
      internal::ExteriorSamples(samples, internal::Viewpoints(mesh, o), o, nullptr);
  models_.push_back(std::move(model));
  return absl::OkStatus();
}

const RecognitionModel* RecognitionLibrary::Find(const std::string& id) const {
  for (const RecognitionModel& m : models_) {
    if (m.id == id) return &m;
  }
  return nullptr;
}

}  // namespace hybridmap::mapping
