#include "client/scan_message.h"

#include <algorithm>
#include <limits>
#include <memory>

#include "absl/strings/str_cat.h"
#include "proto/wire.h"

namespace hybridmap::client {

uint32_t ChunkCount(size_t payload_bytes, size_t chunk_bytes) {
  if (payload_bytes == 0) return 1;
  return static_cast<uint32_t>((payload_bytes + chunk_bytes - 1) / chunk_bytes);
}

void EncodingToProto(const core::EncodedCloud& encoded, v1::PointCloudEncoding* out) {
  out->set_codec(encoded.codec);
  out->set_codec_version(encoded.codec_version);
  out->set_point_count(encoded.point_count);
  out->set_quantization_bits(static_cast<uint32_t>(encoded.quantization_bits));
  out->set_has_intensity(encoded.has_intensity);
}

absl::StatusOr<std::vector<v1::ScanUpload>> BuildScanUploads(const ScanHeaderFields& fields,
                                                             const core::EncodedCloud& encoded,
                                                             size_t chunk_bytes) {
  if (encoded.bytes.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("scan seq ", fields.seq, ": empty payload"));
  }
  if (chunk_bytes == 0 || chunk_bytes > kMaxChunkBytes) {
    return absl::InvalidArgumentError(absl::StrCat("chunk size ", chunk_bytes, " out of range"));
  }
  const uint32_t count = ChunkCount(encoded.bytes.size(), chunk_bytes);
  std::vector<v1::ScanUpload> messages(count);
  auto owned_header = std::make_unique<v1::ScanHeader>();
  v1::ScanHeader& header = *owned_header;
  header.set_map_id(fields.map_id);
  header.set_robot_id(fields.robot_id);
  header.set_session_id(fields.session_id);
  header.set_seq(fields.seq);
  header.set_stamp_ns(fields.stamp_ns);
  wire::ToProto(fields.odom_pose, header.mutable_odom_pose());
  wire::ToProto(fields.extrinsic, header.mutable_extrinsic());
  header.set_sensor_kind(fields.sensor_kind);
  header.set_own_odom_frame(fields.own_odom_frame);
  header.set_session_fingerprint(fields.session_fingerprint);
  EncodingToProto(encoded, header.mutable_encoding());
  header.set_payload_bytes(encoded.bytes.size());
  header.set_payload_crc32(wire::PayloadCrc32(encoded.bytes));
  messages[0].set_allocated_header(owned_header.release());
  for (uint32_t i = 0; i < count; ++i) {
    const size_t offset = size_t{i} * chunk_bytes;
    messages[i].set_chunk_index(i);
    messages[i].set_chunk_count(count);
    messages[i].set_data(encoded.bytes.substr(offset, chunk_bytes));
  }
  return messages;
}

}  // namespace hybridmap::client
