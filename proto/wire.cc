#include "proto/wire.h"

#include <zlib.h>

#include <algorithm>
#include <limits>

#include "absl/strings/str_cat.h"

namespace hybridmap::wire {

void ToProto(const Eigen::Vector3d& v, v1::Vector3* out) {
  out->set_x(v.x());
  out->set_y(v.y());
  out->set_z(v.z());
}

Eigen::Vector3d FromProto(const v1::Vector3& v) { return {v.x(), v.y(), v.z()}; }

void ToProto(const core::Pose& pose, v1::Pose* out) {
  ToProto(pose.translation, out->mutable_translation());
  out->mutable_rotation()->set_x(pose.rotation.x());
  out->mutable_rotation()->set_y(pose.rotation.y());
  out->mutable_rotation()->set_z(pose.rotation.z());
  out->mutable_rotation()->set_w(pose.rotation.w());
}

core::Pose FromProto(const v1::Pose& pose) {
  core::Pose out;
  out.translation = FromProto(pose.translation());
  if (pose.has_rotation()) {
    const v1::Quaternion& q = pose.rotation();
    out.rotation = Eigen::Quaterniond(q.w(), q.x(), q.y(), q.z()).normalized();
  }
  return out;
}

void ToProto(const core::TileKey& key, v1::TileKey* out) {
  out->set_layer(core::LayerName(key.layer));
  out->set_lod(static_cast<uint32_t>(key.lod));
  out->set_ix(key.ix);
  out->set_iy(key.iy);
  out->set_iz(key.iz);
}

absl::StatusOr<core::TileKey> FromProto(const v1::TileKey& key, absl::string_view field) {
  core::TileKey out;
  if (!core::ParseLayer(key.layer(), &out.layer)) {
    std::string known;
    for (int i = 0; i < core::kLayerCount; ++i) {
      absl::StrAppend(&known, i == 0 ? "" : ", ", core::LayerName(static_cast<core::Layer>(i)));
    }
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".layer \"", key.layer(), "\" is not a known layer (", known, ")"));
  }
  if (key.lod() >= static_cast<uint32_t>(core::kLodCount)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".lod ", key.lod(), " is out of range 0..", core::kLodCount - 1));
  }
  out.lod = static_cast<int>(key.lod());
  out.ix = key.ix();
  out.iy = key.iy();
  out.iz = key.iz();
  return out;
}

uint32_t PayloadCrc32(absl::string_view bytes) {
  uLong crc = crc32(0L, Z_NULL, 0);
  // zlib takes uInt lengths; feed large payloads in pieces.
  constexpr size_t kStep = std::numeric_limits<uInt>::max();
  for (size_t offset = 0; offset < bytes.size(); offset += kStep) {
    const size_t n = std::min(kStep, bytes.size() - offset);
    crc = crc32(crc, reinterpret_cast<const Bytef*>(bytes.data() + offset), static_cast<uInt>(n));
  }
  return static_cast<uint32_t>(crc);
}

}  // namespace hybridmap::wire
