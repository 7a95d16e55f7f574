// Turning one encoded scan into the ScanUpload messages of the ingest stream (ingest.proto):
// header on chunk 0 only, payload split into chunks of at most kMaxChunkBytes, CRC-32 of the
// whole payload in the header. Pure functions, no network.
#ifndef HYBRIDMAP_CLIENT_SCAN_MESSAGE_H_
#define HYBRIDMAP_CLIENT_SCAN_MESSAGE_H_

#include <cstddef>
#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/draco_codec.h"
#include "core/pose.h"
#include "hybridmap/v1/ingest.pb.h"

namespace hybridmap::client {

// Payload bytes per chunk (ingest.proto: "chunks of at most 1 MiB").
inline constexpr size_t kMaxChunkBytes = size_t{1} << 20;
// No message of the stream may exceed this (ingest.proto); a chunk plus its header stays far below.
inline constexpr size_t kMaxMessageBytes = size_t{4} << 20;

// Number of chunks for a payload: ceil(payload_bytes / chunk_bytes), at least 1.
uint32_t ChunkCount(size_t payload_bytes, size_t chunk_bytes = kMaxChunkBytes);

// What a scan header carries besides the payload facts BuildScanUploads fills in.
struct ScanHeaderFields {
  std::string map_id;
  std::string robot_id;
  std::string session_id;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;
  core::Pose odom_pose;  // map ← base (odom ← base with own_odom_frame)
  core::Pose extrinsic;  // base ← sensor
  v1::SensorKind sensor_kind = v1::SENSOR_KIND_UNSPECIFIED;
  bool own_odom_frame = false;        // ingest.proto ScanHeader.own_odom_frame
  std::string session_fingerprint{};  // ingest.proto ScanHeader.session_fingerprint; empty: none
};

// The encoding facts of `encoded` (codec, version, count, bits, intensity) as sent.
void EncodingToProto(const core::EncodedCloud& encoded, v1::PointCloudEncoding* out);

// The messages of one scan, in send order. Sets encoding, payload_bytes and payload_crc32 from
// `encoded`. INVALID_ARGUMENT for an empty payload.
absl::StatusOr<std::vector<v1::ScanUpload>> BuildScanUploads(const ScanHeaderFields& fields,
                                                             const core::EncodedCloud& encoded,
                                                             size_t chunk_bytes = kMaxChunkBytes);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_SCAN_MESSAGE_H_
