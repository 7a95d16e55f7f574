#include "core/hybrid_codec.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/draco_codec.h"
#include "core/point_cloud.h"
#include "draco/compression/decode.h"
#include "draco/compression/encode.h"
#include "draco/mesh/mesh.h"
#include "draco/mesh/triangle_soup_mesh_builder.h"

namespace hybridmap::core {
namespace {

static_assert(sizeof(float) == 4 && sizeof(double) == 8, "IEEE 754 floats expected");
// The format is little-endian; memcpy of host values is right only on little-endian hosts.
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "little-endian host expected");

constexpr uint8_t kDracoMeshGeometry = 1;  // draco::TRIANGULAR_MESH in the Draco header

// ---- byte writer / reader ------------------------------------------------------------------

class Writer {
 public:
  explicit Writer(std::string* out) : out_(out) {}
  template <typename T>
  void Put(T value) {
    char buf[sizeof(T)];
    std::memcpy(buf, &value, sizeof(T));
    out_->append(buf, sizeof(T));
  }
  void PutString(const std::string& s) {
    Put<uint16_t>(static_cast<uint16_t>(s.size()));
    out_->append(s);
  }
  void PutBlob(absl::string_view b) {
    Put<uint32_t>(static_cast<uint32_t>(b.size()));
    out_->append(b.data(), b.size());
  }
  void PutVec3f(const Eigen::Vector3f& v) {
    for (int i = 0; i < 3; ++i) Put<float>(v[i]);
  }
  void PutVec3d(const Eigen::Vector3d& v) {
    for (int i = 0; i < 3; ++i) Put<double>(v[i]);
  }

 private:
  std::string* out_;
};

class Reader {
 public:
  explicit Reader(absl::string_view in, size_t base_offset) : in_(in), base_(base_offset) {}
  template <typename T>
  absl::Status Get(const char* what, T* value) {
    if (in_.size() - pos_ < sizeof(T)) return Truncated(what, sizeof(T));
    std::memcpy(value, in_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return absl::OkStatus();
  }
  absl::Status GetString(const char* what, uint32_t max_bytes, std::string* s) {
    uint16_t n = 0;
    if (absl::Status st = Get(what, &n); !st.ok()) return st;
    if (n > max_bytes) {
      return absl::InvalidArgumentError(
          absl::StrCat(what, " claims ", n, " bytes, over the limit of ", max_bytes));
    }
    if (in_.size() - pos_ < n) return Truncated(what, n);
    s->assign(in_.data() + pos_, n);
    pos_ += n;
    return absl::OkStatus();
  }
  absl::Status GetBlob(const char* what, absl::string_view* b) {
    uint32_t n = 0;
    if (absl::Status st = Get(what, &n); !st.ok()) return st;
    if (in_.size() - pos_ < n) return Truncated(what, n);
    *b = in_.substr(pos_, n);
    pos_ += n;
    return absl::OkStatus();
  }
  absl::Status GetVec3f(const char* what, Eigen::Vector3f* v) {
    for (int i = 0; i < 3; ++i) {
      if (absl::Status st = Get(what, &(*v)[i]); !st.ok()) return st;
    }
    return FiniteOrError(what, v->allFinite());
  }
  absl::Status GetVec3d(const char* what, Eigen::Vector3d* v) {
    for (int i = 0; i < 3; ++i) {
      if (absl::Status st = Get(what, &(*v)[i]); !st.ok()) return st;
    }
    return FiniteOrError(what, v->allFinite());
  }
  absl::Status FiniteOrError(const char* what, bool finite) const {
    if (finite) return absl::OkStatus();
    return absl::InvalidArgumentError(
        absl::StrCat(what, " before byte ", base_ + pos_, " is not finite"));
  }
  bool done() const { return pos_ == in_.size(); }
  size_t offset() const { return base_ + pos_; }

 private:
  absl::Status Truncated(const char* what, size_t need) const {
    return absl::InvalidArgumentError(absl::StrCat("payload truncated: ", what, " at byte ",
                                                   base_ + pos_, " needs ", need, " bytes, ",
                                                   in_.size() - pos_, " left"));
  }
  absl::string_view in_;
  size_t base_;
  size_t pos_ = 0;
};

#define HYBRID_RETURN_IF_ERROR(expr)                 \
  do {                                               \
    const ::absl::Status hybrid_status_ = (expr);    \
    if (!hybrid_status_.ok()) return hybrid_status_; \
  } while (false)

// ---- validation ----------------------------------------------------------------------------

absl::Status CheckOptions(const HybridEncodeOptions& o) {
  if (!(o.tile_edge_m > 0.0) || !std::isfinite(o.tile_edge_m)) {
    return absl::InvalidArgumentError(absl::StrCat("tile_edge_m must be > 0, got ", o.tile_edge_m));
  }
  for (int bits : {o.point_quantization_bits, o.mesh_quantization_bits}) {
    if (bits < 1 || bits > 30) {
      return absl::InvalidArgumentError(
          absl::StrCat("quantization bits must be within 1..30, got ", bits));
    }
  }
  if (o.compression_level < 0 || o.compression_level > 10) {
    return absl::InvalidArgumentError(
        absl::StrCat("compression_level must be within 0..10, got ", o.compression_level));
  }
  if (o.target_part_bytes == 0) return absl::InvalidArgumentError("target_part_bytes is 0");
  return absl::OkStatus();
}

absl::Status CheckString(const std::string& s, const char* what) {
  if (s.size() > HybridDecodeLimits{}.max_string_bytes) {
    return absl::InvalidArgumentError(absl::StrCat(what, " has ", s.size(),
                                                   " bytes, over the limit of ",
                                                   HybridDecodeLimits{}.max_string_bytes));
  }
  return absl::OkStatus();
}

absl::Status CheckPoints(const std::vector<Eigen::Vector3f>& pts, absl::string_view what) {
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!pts[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": point ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

// ---- Draco blobs ---------------------------------------------------------------------------

absl::StatusOr<std::string> EncodePoints(const std::vector<Eigen::Vector3f>& points,
                                         const HybridEncodeOptions& o) {
  if (points.empty()) return std::string();
  PointCloud cloud;
  cloud.points = points;
  DracoEncodeOptions d;
  d.quantization_bits = o.point_quantization_bits;
  d.compression_level = o.compression_level;
  absl::StatusOr<EncodedCloud> enc = EncodeDraco(cloud, d);
  if (!enc.ok()) return enc.status();
  return std::move(enc->bytes);
}

absl::Status DecodePoints(absl::string_view blob, const HybridDecodeLimits& limits,
                          const char* what, std::vector<Eigen::Vector3f>* out) {
  out->clear();
  if (blob.empty()) return absl::OkStatus();
  DracoDecodeLimits d;
  d.max_points = limits.max_points_per_record;
  d.max_bytes = limits.max_payload_bytes;
  absl::StatusOr<PointCloud> cloud = DecodeDraco(blob, d);
  if (!cloud.ok()) {
    return absl::Status(cloud.status().code(), absl::StrCat(what, ": ", cloud.status().message()));
  }
  if (cloud->has_intensity()) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": unexpected intensity attribute"));
  }
  *out = std::move(cloud->points);
  return absl::OkStatus();
}

// The Draco blob of `mesh`; *points: the vertices a decoder gets back (Draco merges duplicate
// positions, drops vertices no triangle uses and splits non-manifold ones).
absl::StatusOr<std::string> EncodeMesh(const TriangleMesh& mesh, const HybridEncodeOptions& o,
                                       uint32_t* points) {
  *points = 0;
  if (mesh.triangles.empty()) return std::string();
  draco::TriangleSoupMeshBuilder builder;
  builder.Start(static_cast<int>(mesh.triangles.size()));
  const int pos = builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  for (size_t f = 0; f < mesh.triangles.size(); ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    builder.SetAttributeValuesForFace(pos, draco::FaceIndex(static_cast<uint32_t>(f)),
                                      mesh.vertices[t[0]].data(), mesh.vertices[t[1]].data(),
                                      mesh.vertices[t[2]].data());
  }
  std::unique_ptr<draco::Mesh> dm = builder.Finalize();
  if (!dm) return absl::InternalError("Draco mesh builder failed");
  draco::Encoder encoder;
  encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, o.mesh_quantization_bits);
  const int speed = 10 - o.compression_level;
  encoder.SetSpeedOptions(speed, speed);
  encoder.SetEncodingMethod(draco::MESH_EDGEBREAKER_ENCODING);
  encoder.SetTrackEncodedProperties(true);  // num_encoded_points(): the decoded vertex count
  draco::EncoderBuffer buffer;
  const draco::Status s = encoder.EncodeMeshToBuffer(*dm, &buffer);
  if (!s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("Draco mesh encode: ", s.error_msg_string()));
  }
  *points = static_cast<uint32_t>(encoder.num_encoded_points());
  return std::string(buffer.data(), buffer.size());
}

absl::Status DecodeMesh(absl::string_view blob, const HybridDecodeLimits& limits,
                        TriangleMesh* mesh) {
  mesh->vertices.clear();
  mesh->triangles.clear();
  if (blob.empty()) return absl::OkStatus();
  if (blob.size() < 11 || blob.substr(0, 5) != "DRACO") {
    return absl::InvalidArgumentError("mesh blob is not Draco data (no DRACO magic)");
  }
  if (static_cast<uint8_t>(blob[7]) != kDracoMeshGeometry) {
    return absl::InvalidArgumentError(absl::StrCat("mesh blob holds Draco geometry type ",
                                                   int{static_cast<uint8_t>(blob[7])},
                                                   ", expected a triangular mesh"));
  }
  draco::DecoderBuffer buffer;
  buffer.Init(blob.data(), blob.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
  if (!decoded.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("Draco mesh decode failed: ", decoded.status().error_msg_string()));
  }
  const std::unique_ptr<draco::Mesh> dm = std::move(decoded).value();
  if (dm->num_points() > limits.max_points_per_record ||
      dm->num_faces() > limits.max_points_per_record) {
    return absl::ResourceExhaustedError(
        absl::StrCat("mesh has ", dm->num_points(), " vertices and ", dm->num_faces(),
                     " faces, over the limit of ", limits.max_points_per_record));
  }
  const draco::PointAttribute* pos = dm->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (pos == nullptr || pos->num_components() != 3 || pos->data_type() != draco::DT_FLOAT32) {
    return absl::InvalidArgumentError("Draco mesh has no float32 xyz POSITION attribute");
  }
  mesh->vertices.resize(dm->num_points());
  for (draco::PointIndex i(0); i < dm->num_points(); ++i) {
    Eigen::Vector3f& v = mesh->vertices[i.value()];
    pos->GetValue(pos->mapped_index(i), v.data());
    if (!v.allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("mesh vertex ", i.value(), " is not finite"));
    }
  }
  mesh->triangles.resize(dm->num_faces());
  for (draco::FaceIndex f(0); f < dm->num_faces(); ++f) {
    const draco::Mesh::Face& face = dm->face(f);
    for (int k = 0; k < 3; ++k) {
      if (face[k].value() >= dm->num_points()) {
        return absl::InvalidArgumentError(
            absl::StrCat("mesh face ", f.value(), " refers to a missing vertex"));
      }
      mesh->triangles[f.value()][k] = static_cast<int>(face[k].value());
    }
  }
  return absl::OkStatus();
}

// ---- records -------------------------------------------------------------------------------

absl::Status EncodePlaneRecord(const StructurePlane& p, const HybridEncodeOptions& o,
                               std::string* out) {
  if (!p.coefficients.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat("plane ", p.id, " has non-finite coefficients"));
  }
  if (static_cast<int>(p.kind) > static_cast<int>(PlaneKind::kWall)) {
    return absl::InvalidArgumentError(absl::StrCat("plane ", p.id, " has an unknown kind"));
  }
  HYBRID_RETURN_IF_ERROR(CheckPoints(p.outline, absl::StrCat("plane ", p.id, " outline")));
  HYBRID_RETURN_IF_ERROR(CheckPoints(p.inliers, absl::StrCat("plane ", p.id, " inliers")));
  absl::StatusOr<std::string> inliers = EncodePoints(p.inliers, o);
  if (!inliers.ok()) return inliers.status();
  Writer w(out);
  w.Put<uint64_t>(p.id);
  w.Put<uint8_t>(static_cast<uint8_t>(p.kind));
  for (int i = 0; i < 4; ++i) w.Put<double>(p.coefficients[i]);
  w.Put<uint32_t>(static_cast<uint32_t>(p.outline.size()));
  for (const Eigen::Vector3f& v : p.outline) w.PutVec3f(v);
  w.PutBlob(*inliers);
  return absl::OkStatus();
}

absl::Status DecodePlaneRecord(Reader& r, const HybridDecodeLimits& limits, StructurePlane* p) {
  HYBRID_RETURN_IF_ERROR(r.Get("plane id", &p->id));
  uint8_t kind = 0;
  HYBRID_RETURN_IF_ERROR(r.Get("plane kind", &kind));
  if (kind > static_cast<uint8_t>(PlaneKind::kWall)) {
    return absl::InvalidArgumentError(
        absl::StrCat("plane ", p->id, " has unknown kind ", int{kind}));
  }
  p->kind = static_cast<PlaneKind>(kind);
  for (int i = 0; i < 4; ++i)
    HYBRID_RETURN_IF_ERROR(r.Get("plane coefficients", &p->coefficients[i]));
  HYBRID_RETURN_IF_ERROR(r.FiniteOrError("plane coefficients", p->coefficients.allFinite()));
  uint32_t n = 0;
  HYBRID_RETURN_IF_ERROR(r.Get("outline size", &n));
  if (n > limits.max_outline_points) {
    return absl::ResourceExhaustedError(absl::StrCat("plane ", p->id, " outline claims ", n,
                                                     " points, over the limit of ",
                                                     limits.max_outline_points));
  }
  p->outline.resize(n);
  for (uint32_t i = 0; i < n; ++i)
    HYBRID_RETURN_IF_ERROR(r.GetVec3f("outline point", &p->outline[i]));
  absl::string_view blob;
  HYBRID_RETURN_IF_ERROR(r.GetBlob("plane inliers", &blob));
  return DecodePoints(blob, limits, "plane inliers", &p->inliers);
}

absl::Status EncodeObjectRecord(const ObjectInstance& ob, std::string* out) {
  HYBRID_RETURN_IF_ERROR(CheckString(ob.id, "object id"));
  HYBRID_RETURN_IF_ERROR(CheckString(ob.model_id, "object model_id"));
  HYBRID_RETURN_IF_ERROR(CheckString(ob.class_name, "object class"));
  const Eigen::Vector4d q = ob.pose.rotation.coeffs();
  HYBRID_RETURN_IF_ERROR(
      ValidatePose(ob.pose.translation, q, absl::StrCat("object ", ob.id, " pose")));
  if (!ob.size.allFinite() || !ob.bbox_min.allFinite() || !ob.bbox_max.allFinite() ||
      !std::isfinite(ob.confidence) || !std::isfinite(ob.fitness_rmse_m)) {
    return absl::InvalidArgumentError(absl::StrCat("object ", ob.id, " has non-finite values"));
  }
  Writer w(out);
  w.PutString(ob.id);
  w.PutString(ob.model_id);
  w.PutString(ob.class_name);
  w.PutVec3d(ob.pose.translation);
  for (int i = 0; i < 4; ++i) w.Put<double>(q[i]);  // x y z w
  w.PutVec3d(ob.size);
  w.Put<double>(ob.confidence);
  w.PutVec3d(ob.bbox_min);
  w.PutVec3d(ob.bbox_max);
  w.Put<uint64_t>(ob.cluster_id);
  w.Put<double>(ob.fitness_rmse_m);
  return absl::OkStatus();
}

absl::Status DecodeObjectRecord(Reader& r, const HybridDecodeLimits& limits, ObjectInstance* ob) {
  HYBRID_RETURN_IF_ERROR(r.GetString("object id", limits.max_string_bytes, &ob->id));
  HYBRID_RETURN_IF_ERROR(r.GetString("object model_id", limits.max_string_bytes, &ob->model_id));
  HYBRID_RETURN_IF_ERROR(r.GetString("object class", limits.max_string_bytes, &ob->class_name));
  HYBRID_RETURN_IF_ERROR(r.GetVec3d("object position", &ob->pose.translation));
  Eigen::Vector4d q;
  for (int i = 0; i < 4; ++i) HYBRID_RETURN_IF_ERROR(r.Get("object rotation", &q[i]));
  HYBRID_RETURN_IF_ERROR(
      ValidatePose(ob->pose.translation, q, absl::StrCat("object ", ob->id, " pose")));
  ob->pose.rotation.coeffs() = q;
  HYBRID_RETURN_IF_ERROR(r.GetVec3d("object size", &ob->size));
  HYBRID_RETURN_IF_ERROR(r.Get("object confidence", &ob->confidence));
  HYBRID_RETURN_IF_ERROR(r.FiniteOrError("object confidence", std::isfinite(ob->confidence)));
  HYBRID_RETURN_IF_ERROR(r.GetVec3d("object bbox_min", &ob->bbox_min));
  HYBRID_RETURN_IF_ERROR(r.GetVec3d("object bbox_max", &ob->bbox_max));
  HYBRID_RETURN_IF_ERROR(r.Get("object cluster_id", &ob->cluster_id));
  HYBRID_RETURN_IF_ERROR(r.Get("object fitness", &ob->fitness_rmse_m));
  return r.FiniteOrError("object fitness", std::isfinite(ob->fitness_rmse_m));
}

// *points (when given): the vertices the record decodes to (EncodeMesh).
absl::Status EncodeMeshRecord(const TriangleMesh& m, const HybridEncodeOptions& o, std::string* out,
                              uint32_t* points = nullptr) {
  HYBRID_RETURN_IF_ERROR(CheckPoints(m.vertices, absl::StrCat("mesh ", m.id)));
  const int n = static_cast<int>(m.vertices.size());
  for (size_t f = 0; f < m.triangles.size(); ++f) {
    if ((m.triangles[f].array() < 0).any() || (m.triangles[f].array() >= n).any()) {
      return absl::InvalidArgumentError(
          absl::StrCat("mesh ", m.id, " triangle ", f, " has an index out of 0..", n - 1));
    }
  }
  uint32_t encoded_points = 0;
  absl::StatusOr<std::string> blob = EncodeMesh(m, o, &encoded_points);
  if (!blob.ok()) return blob.status();
  if (points != nullptr) *points = encoded_points;
  Writer w(out);
  w.Put<uint64_t>(m.id);
  w.Put<uint64_t>(m.cluster_id);
  w.PutBlob(*blob);
  return absl::OkStatus();
}

absl::Status DecodeMeshRecord(Reader& r, const HybridDecodeLimits& limits, TriangleMesh* m) {
  HYBRID_RETURN_IF_ERROR(r.Get("mesh id", &m->id));
  HYBRID_RETURN_IF_ERROR(r.Get("mesh cluster_id", &m->cluster_id));
  absl::string_view blob;
  HYBRID_RETURN_IF_ERROR(r.GetBlob("mesh geometry", &blob));
  return DecodeMesh(blob, limits, m);
}

absl::Status EncodeClusterRecord(const Cluster& c, const HybridEncodeOptions& o, std::string* out) {
  HYBRID_RETURN_IF_ERROR(CheckPoints(c.points, absl::StrCat("cluster ", c.id)));
  absl::StatusOr<std::string> blob = EncodePoints(c.points, o);
  if (!blob.ok()) return blob.status();
  Writer w(out);
  w.Put<uint64_t>(c.id);
  w.PutBlob(*blob);
  return absl::OkStatus();
}

absl::Status DecodeClusterRecord(Reader& r, const HybridDecodeLimits& limits, Cluster* c) {
  HYBRID_RETURN_IF_ERROR(r.Get("cluster id", &c->id));
  absl::string_view blob;
  HYBRID_RETURN_IF_ERROR(r.GetBlob("cluster points", &blob));
  return DecodePoints(blob, limits, "cluster points", &c->points);
}

// ---- container -----------------------------------------------------------------------------

std::string WrapRecords(Layer layer, uint32_t count, absl::string_view body) {
  std::string out;
  out.reserve(kHybridHeaderBytes + body.size());
  out.append(kHybridMagic, 4);
  Writer w(&out);
  w.Put<uint8_t>(kHybridFormatVersion);
  w.Put<uint8_t>(static_cast<uint8_t>(layer));
  w.Put<uint16_t>(0);  // flags, none defined
  w.Put<uint32_t>(count);
  w.Put<uint32_t>(static_cast<uint32_t>(body.size()));
  out.append(body.data(), body.size());
  return out;
}

struct Header {
  Layer layer = Layer::kStructure;
  uint32_t count = 0;
};

absl::StatusOr<Header> ParseHeader(absl::string_view payload, const HybridDecodeLimits& limits) {
  if (payload.size() > limits.max_payload_bytes) {
    return absl::ResourceExhaustedError(absl::StrCat("hybrid payload has ", payload.size(),
                                                     " bytes, over the limit of ",
                                                     limits.max_payload_bytes));
  }
  if (payload.size() < kHybridHeaderBytes) {
    return absl::InvalidArgumentError(absl::StrCat("hybrid payload of ", payload.size(),
                                                   " bytes is shorter than its ",
                                                   kHybridHeaderBytes, "-byte header"));
  }
  if (payload.substr(0, 4) != absl::string_view(kHybridMagic, 4)) {
    return absl::InvalidArgumentError("not a hybrid layer payload (no HMHL magic)");
  }
  Reader r(payload.substr(4, kHybridHeaderBytes - 4), 4);
  uint8_t version = 0, layer = 0;
  uint16_t flags = 0;
  uint32_t count = 0, body = 0;
  HYBRID_RETURN_IF_ERROR(r.Get("format version", &version));
  HYBRID_RETURN_IF_ERROR(r.Get("layer", &layer));
  HYBRID_RETURN_IF_ERROR(r.Get("flags", &flags));
  HYBRID_RETURN_IF_ERROR(r.Get("record count", &count));
  HYBRID_RETURN_IF_ERROR(r.Get("body length", &body));
  if (version != kHybridFormatVersion) {
    return absl::InvalidArgumentError(absl::StrCat("hybrid payload format version ", int{version},
                                                   " is not supported (this build reads ",
                                                   int{kHybridFormatVersion}, ")"));
  }
  if (layer < static_cast<uint8_t>(Layer::kStructure) ||
      layer > static_cast<uint8_t>(Layer::kClusters)) {
    return absl::InvalidArgumentError(
        absl::StrCat("hybrid payload names layer ", int{layer}, ", not a hybrid layer"));
  }
  if (flags != 0) {
    return absl::InvalidArgumentError(absl::StrCat("hybrid payload has unknown flags ", flags));
  }
  if (count > limits.max_records) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "hybrid payload claims ", count, " records, over the limit of ", limits.max_records));
  }
  if (body != payload.size() - kHybridHeaderBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("hybrid payload body is ", payload.size() - kHybridHeaderBytes,
                     " bytes, its header says ", body, " (truncated or corrupt)"));
  }
  return Header{static_cast<Layer>(layer), count};
}

// Encodes each record with `encode` and returns the record bodies, one per record.
template <typename T, typename Fn>
absl::StatusOr<std::vector<std::string>> EncodeEach(const std::vector<T>& items, Fn encode) {
  std::vector<std::string> out(items.size());
  for (size_t i = 0; i < items.size(); ++i) {
    HYBRID_RETURN_IF_ERROR(encode(items[i], &out[i]));
  }
  return out;
}

std::string Concat(const std::vector<std::string>& bodies) {
  std::string all;
  for (const std::string& b : bodies) all += b;
  return all;
}

template <typename T, typename IdOf>
absl::Status CheckUniqueIds(const std::vector<T>& items, IdOf id_of, const char* what) {
  std::set<decltype(id_of(items[0]))> seen;
  for (const T& it : items) {
    if (!seen.insert(id_of(it)).second) {
      return absl::InvalidArgumentError(absl::StrCat(what, " id ", id_of(it), " appears twice"));
    }
  }
  return absl::OkStatus();
}

TileKey KeyAt(const Eigen::Vector3d& p, double edge, Layer layer) {
  return TileOf(p, edge, layer, /*lod=*/0);
}

Eigen::Vector3d Centroid(const std::vector<Eigen::Vector3f>& pts) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3f& p : pts) c += p.cast<double>();
  return pts.empty() ? c : Eigen::Vector3d(c / static_cast<double>(pts.size()));
}

// Records (body bytes + point count) grouped per tile, packed into parts.
struct PendingRecord {
  std::string body;
  uint32_t points = 0;
};

void Pack(const TileKey& key, std::vector<PendingRecord> records, size_t target,
          std::vector<HybridTile>* out) {
  HybridTile tile;
  tile.key = key;
  std::string body;
  uint32_t count = 0, points = 0;
  auto flush = [&] {
    if (count == 0) return;
    tile.parts.push_back({WrapRecords(key.layer, count, body), points});
    body.clear();
    count = 0;
    points = 0;
  };
  for (PendingRecord& r : records) {
    if (count > 0 && body.size() + r.body.size() > target) flush();
    body += r.body;
    points += r.points;
    ++count;
  }
  flush();
  out->push_back(std::move(tile));
}

template <typename T>
absl::Status DecodeRecords(Reader& r, uint32_t count, const HybridDecodeLimits& limits,
                           absl::Status (*decode)(Reader&, const HybridDecodeLimits&, T*),
                           std::vector<T>* out) {
  for (uint32_t i = 0; i < count; ++i) {
    T item;
    const size_t at = r.offset();
    if (absl::Status s = decode(r, limits, &item); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("record ", i, " (byte ", at, "): ", s.message()));
    }
    out->push_back(std::move(item));
  }
  return absl::OkStatus();
}

// Appends `items` to `into` unless an id is already there (or twice in `items`).
template <typename T, typename IdOf>
absl::Status AppendUnique(std::vector<T> items, IdOf id_of, const char* what,
                          std::vector<T>* into) {
  std::set<decltype(id_of(items[0]))> ids;
  for (const T& it : *into) ids.insert(id_of(it));
  for (const T& it : items) {
    if (!ids.insert(id_of(it)).second) {
      return absl::InvalidArgumentError(absl::StrCat(what, " ", id_of(it), " appears twice"));
    }
  }
  for (T& it : items) into->push_back(std::move(it));
  return absl::OkStatus();
}

absl::Status MergeInto(HybridMap part, HybridMap* map) {
  // Planes: fragments of a known id must agree with it; their inliers are appended.
  std::map<uint64_t, size_t> index;
  for (size_t i = 0; i < map->planes.size(); ++i) index[map->planes[i].id] = i;
  std::map<uint64_t, const StructurePlane*> seen;
  for (const StructurePlane& p : part.planes) {
    auto it = index.find(p.id);
    const StructurePlane* known = it != index.end() ? &map->planes[it->second] : nullptr;
    if (auto s = seen.find(p.id); s != seen.end()) known = s->second;
    if (known != nullptr && (known->kind != p.kind || known->coefficients != p.coefficients ||
                             known->outline != p.outline)) {
      return absl::InvalidArgumentError(
          absl::StrCat("fragments of plane ", p.id, " disagree on kind, coefficients or outline"));
    }
    seen.emplace(p.id, &p);
  }
  if (!part.objects.empty())
    HYBRID_RETURN_IF_ERROR(AppendUnique(
        std::move(part.objects), [](const ObjectInstance& o) { return o.id; }, "object",
        &map->objects));
  if (!part.meshes.empty())
    HYBRID_RETURN_IF_ERROR(AppendUnique(
        std::move(part.meshes), [](const TriangleMesh& m) { return m.id; }, "mesh", &map->meshes));
  if (!part.clusters.empty())
    HYBRID_RETURN_IF_ERROR(AppendUnique(
        std::move(part.clusters), [](const Cluster& c) { return c.id; }, "cluster",
        &map->clusters));
  for (StructurePlane& p : part.planes) {
    auto it = index.find(p.id);
    if (it == index.end()) {
      index[p.id] = map->planes.size();
      map->planes.push_back(std::move(p));
    } else {
      StructurePlane& known = map->planes[it->second];
      known.inliers.insert(known.inliers.end(), p.inliers.begin(), p.inliers.end());
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::string> EncodeStructurePayload(const std::vector<StructurePlane>& planes,
                                                   const HybridEncodeOptions& options) {
  HYBRID_RETURN_IF_ERROR(CheckOptions(options));
  auto bodies = EncodeEach(planes, [&](const StructurePlane& p, std::string* out) {
    return EncodePlaneRecord(p, options, out);
  });
  if (!bodies.ok()) return bodies.status();
  return WrapRecords(Layer::kStructure, static_cast<uint32_t>(planes.size()), Concat(*bodies));
}

absl::StatusOr<std::string> EncodeObjectsPayload(const std::vector<ObjectInstance>& objects) {
  auto bodies = EncodeEach(objects, EncodeObjectRecord);
  if (!bodies.ok()) return bodies.status();
  return WrapRecords(Layer::kObjects, static_cast<uint32_t>(objects.size()), Concat(*bodies));
}

absl::StatusOr<std::string> EncodeMeshesPayload(const std::vector<TriangleMesh>& meshes,
                                                const HybridEncodeOptions& options) {
  HYBRID_RETURN_IF_ERROR(CheckOptions(options));
  auto bodies = EncodeEach(meshes, [&](const TriangleMesh& m, std::string* out) {
    return EncodeMeshRecord(m, options, out);
  });
  if (!bodies.ok()) return bodies.status();
  return WrapRecords(Layer::kMeshes, static_cast<uint32_t>(meshes.size()), Concat(*bodies));
}

absl::StatusOr<std::string> EncodeClustersPayload(const std::vector<Cluster>& clusters,
                                                  const HybridEncodeOptions& options) {
  HYBRID_RETURN_IF_ERROR(CheckOptions(options));
  auto bodies = EncodeEach(clusters, [&](const Cluster& c, std::string* out) {
    return EncodeClusterRecord(c, options, out);
  });
  if (!bodies.ok()) return bodies.status();
  return WrapRecords(Layer::kClusters, static_cast<uint32_t>(clusters.size()), Concat(*bodies));
}

namespace {

using PendingTiles = std::map<TileKey, std::vector<PendingRecord>>;

// No two planes, objects, meshes or clusters of `map` share an id.
absl::Status CheckAllUniqueIds(const HybridMap& map) {
  if (!map.planes.empty())
    HYBRID_RETURN_IF_ERROR(CheckUniqueIds(
        map.planes, [](const auto& p) { return p.id; }, "plane"));
  if (!map.objects.empty())
    HYBRID_RETURN_IF_ERROR(CheckUniqueIds(
        map.objects, [](const auto& o) { return o.id; }, "object"));
  if (!map.meshes.empty())
    HYBRID_RETURN_IF_ERROR(CheckUniqueIds(
        map.meshes, [](const auto& m) { return m.id; }, "mesh"));
  if (!map.clusters.empty())
    HYBRID_RETURN_IF_ERROR(CheckUniqueIds(
        map.clusters, [](const auto& c) { return c.id; }, "cluster"));
  return absl::OkStatus();
}

// A plane's records into `tiles`: one fragment per tile its inliers fall in, each with the
// whole outline; a plane without inliers goes to the tile of its outline's centroid.
absl::Status AddPlane(const StructurePlane& p, const HybridEncodeOptions& options,
                      PendingTiles* tiles) {
  HYBRID_RETURN_IF_ERROR(CheckPoints(p.inliers, absl::StrCat("plane ", p.id, " inliers")));
  HYBRID_RETURN_IF_ERROR(CheckPoints(p.outline, absl::StrCat("plane ", p.id, " outline")));
  const double edge = options.tile_edge_m;
  std::map<TileKey, StructurePlane> fragments;
  for (const Eigen::Vector3f& v : p.inliers) {
    const TileKey key = KeyAt(v.cast<double>(), edge, Layer::kStructure);
    auto [it, fresh] = fragments.try_emplace(key);
    if (fresh) {
      it->second = p;
      it->second.inliers.clear();
    }
    it->second.inliers.push_back(v);
  }
  if (fragments.empty()) {  // no inliers: the tile of the outline's centroid
    fragments.emplace(KeyAt(Centroid(p.outline), edge, Layer::kStructure), p);
  }
  for (auto& [key, fragment] : fragments) {
    std::string body;
    HYBRID_RETURN_IF_ERROR(EncodePlaneRecord(fragment, options, &body));
    (*tiles)[key].push_back({std::move(body), static_cast<uint32_t>(fragment.inliers.size())});
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::vector<HybridTile>> EncodeHybridTiles(const HybridMap& map,
                                                          const HybridEncodeOptions& options) {
  HYBRID_RETURN_IF_ERROR(CheckOptions(options));
  HYBRID_RETURN_IF_ERROR(CheckAllUniqueIds(map));
  const double edge = options.tile_edge_m;
  PendingTiles tiles;
  auto add = [&](const TileKey& key, std::string body, size_t points) {
    tiles[key].push_back({std::move(body), static_cast<uint32_t>(points)});
  };

  for (const StructurePlane& p : map.planes) HYBRID_RETURN_IF_ERROR(AddPlane(p, options, &tiles));
  for (const ObjectInstance& ob : map.objects) {
    std::string body;
    HYBRID_RETURN_IF_ERROR(EncodeObjectRecord(ob, &body));
    add(KeyAt(ob.pose.translation, edge, Layer::kObjects), std::move(body), 0);
  }
  for (const TriangleMesh& m : map.meshes) {
    std::string body;
    uint32_t decoded_vertices = 0;  // what a reader gets back, not m.vertices.size()
    HYBRID_RETURN_IF_ERROR(EncodeMeshRecord(m, options, &body, &decoded_vertices));
    add(KeyAt(Centroid(m.vertices), edge, Layer::kMeshes), std::move(body), decoded_vertices);
  }
  for (const Cluster& c : map.clusters) {
    std::string body;
    HYBRID_RETURN_IF_ERROR(EncodeClusterRecord(c, options, &body));
    add(KeyAt(Centroid(c.points), edge, Layer::kClusters), std::move(body), c.points.size());
  }

  std::vector<HybridTile> out;
  for (auto& [key, records] : tiles) Pack(key, std::move(records), options.target_part_bytes, &out);
  return out;
}

absl::StatusOr<Layer> InspectHybridPayload(absl::string_view payload,
                                           const HybridDecodeLimits& limits) {
  absl::StatusOr<Header> h = ParseHeader(payload, limits);
  if (!h.ok()) return h.status();
  return h->layer;
}

absl::Status DecodeHybridPayload(absl::string_view payload, const HybridDecodeLimits& limits,
                                 HybridMap* map) {
  absl::StatusOr<Header> h = ParseHeader(payload, limits);
  if (!h.ok()) return h.status();
  Reader r(payload.substr(kHybridHeaderBytes), kHybridHeaderBytes);
  // Decode into `part` first, check it against `map`, then merge: `map` is unchanged on error.
  HybridMap part;
  absl::Status s;
  switch (h->layer) {
    case Layer::kStructure:
      s = DecodeRecords(r, h->count, limits, DecodePlaneRecord, &part.planes);
      break;
    case Layer::kObjects:
      s = DecodeRecords(r, h->count, limits, DecodeObjectRecord, &part.objects);
      break;
    case Layer::kMeshes:
      s = DecodeRecords(r, h->count, limits, DecodeMeshRecord, &part.meshes);
      break;
    case Layer::kClusters:
      s = DecodeRecords(r, h->count, limits, DecodeClusterRecord, &part.clusters);
      break;
    case Layer::kPoints:
      return absl::InternalError("points layer in a hybrid payload");
  }
  if (!s.ok()) return s;
  if (!r.done()) {
    return absl::InvalidArgumentError(absl::StrCat("hybrid payload has trailing bytes after its ",
                                                   h->count, " records (byte ", r.offset(), ")"));
  }
  return MergeInto(std::move(part), map);
}

}  // namespace hybridmap::core
