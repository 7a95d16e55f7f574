// Wire ↔ domain: the one place where hybridmap.v1 messages and core value types meet, shared by
// the server (service/) and the client library. Conversions from the wire here do not
// validate: the server checks what clients send (service/conversion.h) before converting.
#ifndef HYBRIDMAP_PROTO_WIRE_H_
#define HYBRIDMAP_PROTO_WIRE_H_

#include <Eigen/Core>
#include <cstdint>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/pose.h"
#include "core/tile_key.h"
#include "hybridmap/v1/query.pb.h"
#include "hybridmap/v1/types.pb.h"

namespace hybridmap::wire {

// Trailing metadata of a call refused by a quota (RESOURCE_EXHAUSTED; ingest.proto StreamScans):
// milliseconds after which a retry may pass. A RESOURCE_EXHAUSTED without it is not worth a retry
// (a message or scan over a limit).
inline constexpr char kRetryAfterMsKey[] = "hybridmap-retry-after-ms";

void ToProto(const Eigen::Vector3d& v, v1::Vector3* out);
Eigen::Vector3d FromProto(const v1::Vector3& v);

void ToProto(const core::Pose& pose, v1::Pose* out);
// The quaternion is normalised; an absent rotation is identity.
core::Pose FromProto(const v1::Pose& pose);

void ToProto(const core::TileKey& key, v1::TileKey* out);
// INVALID_ARGUMENT naming `field` for an unknown layer or a lod outside 0..kLodCount-1.
absl::StatusOr<core::TileKey> FromProto(const v1::TileKey& key, absl::string_view field);

// ScanHeader.payload_crc32: CRC-32 (ISO-HDLC, zlib's crc32) of the whole payload.
uint32_t PayloadCrc32(absl::string_view bytes);

}  // namespace hybridmap::wire

#endif  // HYBRIDMAP_PROTO_WIRE_H_
