// Binary glTF 2.0 writer (docs/export.md), optionally with KHR_draco_mesh_compression.
#include <cstring>
#include <map>
#include <memory>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "draco/compression/decode.h"
#include "draco/compression/encode.h"
#include "draco/mesh/triangle_soup_mesh_builder.h"
#include "export/internal.h"

namespace hybridmap::exports::internal {
namespace {

using nlohmann::json;

constexpr int kFloat = 5126;
constexpr int kUnsignedInt = 5125;
constexpr int kArrayBuffer = 34962;
constexpr int kElementArrayBuffer = 34963;
constexpr int kModePoints = 0;
constexpr int kModeTriangles = 4;
constexpr char kDracoExtension[] = "KHR_draco_mesh_compression";

class GlbBuilder {
 public:
  explicit GlbBuilder(const ExportOptions& options) : options_(options) {
    doc_["asset"] = {{"version", "2.0"},
                     {"generator", "hybridmap export"},
                     {"extras", {{"map", options.map_name}, {"version", options.version}}}};
    for (const char* key : {"buffers", "bufferViews", "accessors", "meshes", "materials", "nodes"}) {
      doc_[key] = json::array();
    }
  }

  int Material(const std::string& name, const Eigen::Vector3f& rgb, bool double_sided) {
    auto it = materials_.find(name);
    if (it != materials_.end()) return it->second;
    const int index = static_cast<int>(doc_["materials"].size());
    doc_["materials"].push_back(
        {{"name", name},
         {"doubleSided", double_sided},
         {"pbrMetallicRoughness",
          {{"baseColorFactor", {rgb.x(), rgb.y(), rgb.z(), 1.0}},
           {"metallicFactor", 0.0},
           {"roughnessFactor", 1.0}}}});
    materials_[name] = index;
    return index;
  }

  // A POINTS mesh; -1 when there are no points.
  int PointsMesh(const std::string& name, const std::vector<Eigen::Vector3f>& pts, int material) {
    if (pts.empty()) return -1;
    const int pos = PositionAccessor(pts, /*with_view=*/true);
    return AddMesh(name, {{"attributes", {{"POSITION", pos}}},
                          {"mode", kModePoints},
                          {"material", material}});
  }

  // A TRIANGLES mesh, Draco-compressed when asked; -1 when there are no triangles.
  absl::StatusOr<int> TriangleMesh(const std::string& name, const core::TriangleMesh& m,
                                   int material) {
    if (m.triangles.empty()) return -1;
    if (options_.gltf_draco) return DracoMesh(name, m, material);
    const int pos = PositionAccessor(m.vertices, true);
    std::string idx(m.triangles.size() * 12, '\0');
    std::memcpy(idx.data(), m.triangles.data(), idx.size());
    const int view = View(idx, kElementArrayBuffer);
    const int indices = Accessor({{"bufferView", view},
                                  {"componentType", kUnsignedInt},
                                  {"count", m.triangles.size() * 3},
                                  {"type", "SCALAR"}});
    return AddMesh(name, {{"attributes", {{"POSITION", pos}}},
                          {"indices", indices},
                          {"mode", kModeTriangles},
                          {"material", material}});
  }

  int Node(json node) {
    doc_["nodes"].push_back(std::move(node));
    return static_cast<int>(doc_["nodes"].size()) - 1;
  }

  std::string Finish(const std::vector<int>& children) {
    // The map is z up; glTF is y up: the root turns +z into +y (-90° about x).
    json root_node = {{"name", "map"},
                      {"rotation", {-0.70710678118654752, 0.0, 0.0, 0.70710678118654752}}};
    if (!children.empty()) root_node["children"] = children;  // glTF arrays are never empty
    const int root = Node(std::move(root_node));
    doc_["scenes"] = json::array({{{"name", options_.map_name}, {"nodes", {root}}}});
    doc_["scene"] = 0;
    if (used_draco_) {
      doc_["extensionsUsed"] = {kDracoExtension};
      doc_["extensionsRequired"] = {kDracoExtension};
    }
    for (const char* key : {"meshes", "materials", "accessors", "bufferViews"}) {
      if (doc_[key].empty()) doc_.erase(key);
    }
    while (bin_.size() % 4) bin_ += '\0';  // GLB chunks are 4-byte aligned
    if (bin_.empty()) {
      doc_.erase("buffers");
    } else {
      doc_["buffers"].push_back({{"byteLength", bin_.size()}});
    }
    std::string text = doc_.dump();
    while (text.size() % 4) text += ' ';
    const uint32_t total = static_cast<uint32_t>(12 + 8 + text.size() +
                                                 (bin_.empty() ? 0 : 8 + bin_.size()));
    std::string out;
    Put(&out, 0x46546C67u);  // "glTF"
    Put(&out, 2u);
    Put(&out, total);
    Put(&out, static_cast<uint32_t>(text.size()));
    Put(&out, 0x4E4F534Au);  // JSON
    out += text;
    if (!bin_.empty()) {
      Put(&out, static_cast<uint32_t>(bin_.size()));
      Put(&out, 0x004E4942u);  // BIN
      out += bin_;
    }
    return out;
  }

 private:
  static void Put(std::string* out, uint32_t v) {
    char b[4];
    std::memcpy(b, &v, 4);
    out->append(b, 4);
  }

  int View(const std::string& bytes, int target) {
    while (bin_.size() % 4) bin_ += '\0';
    json view = {{"buffer", 0}, {"byteOffset", bin_.size()}, {"byteLength", bytes.size()}};
    if (target != 0) view["target"] = target;
    bin_ += bytes;
    doc_["bufferViews"].push_back(view);
    return static_cast<int>(doc_["bufferViews"].size()) - 1;
  }

  int Accessor(json accessor) {
    doc_["accessors"].push_back(std::move(accessor));
    return static_cast<int>(doc_["accessors"].size()) - 1;
  }

  int PositionAccessor(const std::vector<Eigen::Vector3f>& pts, bool with_view) {
    Eigen::Vector3f lo = pts[0], hi = pts[0];
    for (const auto& p : pts) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    json a = {{"componentType", kFloat},
              {"count", pts.size()},
              {"type", "VEC3"},
              {"min", {lo.x(), lo.y(), lo.z()}},
              {"max", {hi.x(), hi.y(), hi.z()}}};
    if (with_view) {
      std::string bytes(pts.size() * 12, '\0');
      for (size_t i = 0; i < pts.size(); ++i) std::memcpy(&bytes[i * 12], pts[i].data(), 12);
      a["bufferView"] = View(bytes, kArrayBuffer);
    }
    return Accessor(std::move(a));
  }

  int AddMesh(const std::string& name, json primitive) {
    doc_["meshes"].push_back({{"name", name}, {"primitives", json::array({primitive})}});
    return static_cast<int>(doc_["meshes"].size()) - 1;
  }

  absl::StatusOr<int> DracoMesh(const std::string& name, const core::TriangleMesh& m,
                                int material) {
    draco::TriangleSoupMeshBuilder builder;
    builder.Start(static_cast<int>(m.triangles.size()));
    const int att = builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
    for (size_t f = 0; f < m.triangles.size(); ++f) {
      const Eigen::Vector3i& t = m.triangles[f];
      builder.SetAttributeValuesForFace(att, draco::FaceIndex(static_cast<uint32_t>(f)),
                                        m.vertices[t[0]].data(), m.vertices[t[1]].data(),
                                        m.vertices[t[2]].data());
    }
    std::unique_ptr<draco::Mesh> dm = builder.Finalize();
    if (!dm) return absl::InternalError("Draco mesh builder failed");
    draco::Encoder encoder;
    encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION,
                                     options_.draco_quantization_bits);
    encoder.SetSpeedOptions(3, 3);
    encoder.SetEncodingMethod(draco::MESH_EDGEBREAKER_ENCODING);
    draco::EncoderBuffer buffer;
    if (draco::Status s = encoder.EncodeMeshToBuffer(*dm, &buffer); !s.ok()) {
      return absl::InternalError(absl::StrCat("Draco encode of ", name, ": ", s.error_msg_string()));
    }
    // The accessors must describe what a decoder gets: decode once and take counts and bounds.
    draco::DecoderBuffer in;
    in.Init(buffer.data(), buffer.size());
    draco::Decoder decoder;
    auto decoded = decoder.DecodeMeshFromBuffer(&in);
    if (!decoded.ok()) return absl::InternalError("Draco round trip of an export mesh failed");
    const std::unique_ptr<draco::Mesh> back = std::move(decoded).value();
    const draco::PointAttribute* pos = back->GetNamedAttribute(draco::GeometryAttribute::POSITION);
    std::vector<Eigen::Vector3f> pts(back->num_points());
    for (draco::PointIndex i(0); i < back->num_points(); ++i) {
      pos->GetValue(pos->mapped_index(i), pts[i.value()].data());
    }
    const int position = PositionAccessor(pts, /*with_view=*/false);
    const int indices = Accessor(
        {{"componentType", kUnsignedInt}, {"count", back->num_faces() * 3}, {"type", "SCALAR"}});
    const int view = View(std::string(buffer.data(), buffer.size()), 0);
    used_draco_ = true;
    return AddMesh(
        name, {{"attributes", {{"POSITION", position}}},
               {"indices", indices},
               {"mode", kModeTriangles},
               {"material", material},
               {"extensions",
                {{kDracoExtension,
                  {{"bufferView", view},
                   {"attributes", {{"POSITION", dm->attribute(att)->unique_id()}}}}}}}});
  }

  const ExportOptions& options_;
  json doc_;
  std::string bin_;
  std::map<std::string, int> materials_;
  bool used_draco_ = false;
};

}  // namespace

absl::StatusOr<ExportResult> WriteGlb(const core::HybridMap& map, const ModelLibrary& library,
                                      const std::string& out_path, const ExportOptions& options) {
  ExportResult result;
  GlbBuilder glb(options);
  std::vector<int> children;
  for (const auto& p : map.planes) {
    const int mat = glb.Material(PlaneKindName(p.kind), PlaneColour(p.kind), false);
    const int mesh = glb.PointsMesh(absl::StrCat("plane_", p.id), p.inliers, mat);
    if (mesh < 0) continue;
    children.push_back(glb.Node({{"name", absl::StrCat("plane_", p.id)},
                                 {"mesh", mesh},
                                 {"extras", {{"layer", "structure"}, {"kind", PlaneKindName(p.kind)}}}}));
  }
  // One glTF mesh per model; a node per object instance with its pose.
  std::map<std::string, int> model_mesh;
  for (const auto& o : map.objects) {
    auto it = library.find(o.model_id);
    const bool have = it != library.end() && !it->second.mesh.triangles.empty();
    const std::string key = have ? o.model_id : absl::StrCat("box:", o.id);
    if (!have) result.objects_without_model.push_back(o.id);
    if (!model_mesh.count(key)) {
      absl::StatusOr<int> mesh =
          glb.TriangleMesh(have ? o.model_id : absl::StrCat("box_", o.id),
                           have ? it->second.mesh : BoxMesh(o.size),
                           glb.Material("object", kObjectColour, true));
      if (!mesh.ok()) return mesh.status();
      model_mesh[key] = *mesh;
    }
    const Eigen::Quaterniond q = o.pose.rotation.normalized();
    children.push_back(glb.Node(
        {{"name", o.id},
         {"mesh", model_mesh[key]},
         {"translation", {o.pose.translation.x(), o.pose.translation.y(), o.pose.translation.z()}},
         {"rotation", {q.x(), q.y(), q.z(), q.w()}},
         {"extras",
          {{"layer", "objects"}, {"model_id", o.model_id}, {"class", o.class_name},
           {"confidence", o.confidence}}}}));
  }
  for (const auto& m : map.meshes) {
    absl::StatusOr<int> mesh = glb.TriangleMesh(absl::StrCat("mesh_", m.id), m,
                                                glb.Material("mesh", kMeshColour, true));
    if (!mesh.ok()) return mesh.status();
    if (*mesh < 0) continue;
    children.push_back(glb.Node({{"name", absl::StrCat("mesh_", m.id)},
                                 {"mesh", *mesh},
                                 {"extras", {{"layer", "meshes"}, {"cluster_id", m.cluster_id}}}}));
  }
  if (options.include_clusters) {
    for (const auto& c : map.clusters) {
      const int mesh = glb.PointsMesh(absl::StrCat("cluster_", c.id), c.points,
                                      glb.Material("cluster", kClusterColour, false));
      if (mesh >= 0) {
        children.push_back(glb.Node({{"name", absl::StrCat("cluster_", c.id)}, {"mesh", mesh}}));
      }
    }
  }
  const std::string bytes = glb.Finish(children);
  if (absl::Status s = WriteFile(out_path, bytes); !s.ok()) return s;
  result.files.push_back({out_path, bytes.size()});
  return result;
}

}  // namespace hybridmap::exports::internal
