#include "client/scan_message.h"

#include <string>

#include "gtest/gtest.h"
#include "proto/wire.h"

namespace hybridmap::client {
namespace {

TEST(Crc32Test, MatchesTheCheckValue) {
  EXPECT_EQ(wire::PayloadCrc32("123456789"), 0xCBF43926u);  // CRC-32/ISO-HDLC check value
  EXPECT_EQ(wire::PayloadCrc32(""), 0u);
}

TEST(ChunkCountTest, Arithmetic) {
  EXPECT_EQ(ChunkCount(1), 1u);
  EXPECT_EQ(ChunkCount(kMaxChunkBytes), 1u);
  EXPECT_EQ(ChunkCount(kMaxChunkBytes + 1), 2u);
  EXPECT_EQ(ChunkCount(3 * kMaxChunkBytes), 3u);
  EXPECT_EQ(ChunkCount(10, 3), 4u);
}

ScanHeaderFields Fields() {
  ScanHeaderFields fields;
  fields.map_id = "lab";
  fields.robot_id = "r1";
  fields.session_id = "r1.run";
  fields.seq = 7;
  fields.stamp_ns = 123;
  fields.odom_pose.translation = Eigen::Vector3d(1, 2, 3);
  fields.sensor_kind = v1::SENSOR_KIND_TOF_CAMERA;
  return fields;
}

core::EncodedCloud Payload(size_t size) {
  core::EncodedCloud encoded;
  encoded.bytes.resize(size);
  for (size_t i = 0; i < size; ++i) encoded.bytes[i] = static_cast<char>(i * 31 % 251);
  encoded.codec_version = "2.2";
  encoded.point_count = 1000;
  encoded.quantization_bits = 14;
  encoded.has_intensity = true;
  return encoded;
}

TEST(BuildScanUploadsTest, SmallPayloadIsOneMessage) {
  const core::EncodedCloud encoded = Payload(1000);
  auto messages = BuildScanUploads(Fields(), encoded);
  ASSERT_TRUE(messages.ok()) << messages.status();
  ASSERT_EQ(messages->size(), 1u);
  const v1::ScanUpload& m = (*messages)[0];
  EXPECT_EQ(m.chunk_index(), 0u);
  EXPECT_EQ(m.chunk_count(), 1u);
  EXPECT_EQ(m.data(), encoded.bytes);
  const v1::ScanHeader& h = m.header();
  EXPECT_EQ(h.map_id(), "lab");
  EXPECT_EQ(h.seq(), 7u);
  EXPECT_EQ(h.stamp_ns(), 123);
  EXPECT_EQ(h.odom_pose().translation().y(), 2.0);
  EXPECT_EQ(h.odom_pose().rotation().w(), 1.0);
  EXPECT_EQ(h.extrinsic().rotation().w(), 1.0);
  EXPECT_EQ(h.sensor_kind(), v1::SENSOR_KIND_TOF_CAMERA);
  EXPECT_EQ(h.encoding().codec(), "draco");
  EXPECT_EQ(h.encoding().codec_version(), "2.2");
  EXPECT_EQ(h.encoding().point_count(), 1000u);
  EXPECT_EQ(h.encoding().quantization_bits(), 14u);
  EXPECT_TRUE(h.encoding().has_intensity());
  EXPECT_EQ(h.payload_bytes(), 1000u);
  EXPECT_EQ(h.payload_crc32(), wire::PayloadCrc32(encoded.bytes));
}

TEST(BuildScanUploadsTest, LargePayloadIsChunked) {
  const size_t size = 2 * kMaxChunkBytes + 12345;
  const core::EncodedCloud encoded = Payload(size);
  auto messages = BuildScanUploads(Fields(), encoded);
  ASSERT_TRUE(messages.ok()) << messages.status();
  ASSERT_EQ(messages->size(), 3u);
  std::string joined;
  for (size_t i = 0; i < messages->size(); ++i) {
    const v1::ScanUpload& m = (*messages)[i];
    EXPECT_EQ(m.chunk_index(), i);
    EXPECT_EQ(m.chunk_count(), 3u);
    EXPECT_EQ(m.has_header(), i == 0);
    EXPECT_LE(m.data().size(), kMaxChunkBytes);
    EXPECT_LE(m.ByteSizeLong(), kMaxMessageBytes);
    joined += m.data();
  }
  EXPECT_EQ((*messages)[2].data().size(), 12345u);
  EXPECT_EQ(joined, encoded.bytes);
  EXPECT_EQ((*messages)[0].header().payload_bytes(), size);
}

TEST(BuildScanUploadsTest, ExactMultipleHasNoEmptyTail) {
  auto messages = BuildScanUploads(Fields(), Payload(2 * kMaxChunkBytes));
  ASSERT_TRUE(messages.ok());
  ASSERT_EQ(messages->size(), 2u);
  EXPECT_EQ((*messages)[1].data().size(), kMaxChunkBytes);
}

TEST(BuildScanUploadsTest, EmptyPayloadIsRefused) {
  EXPECT_EQ(BuildScanUploads(Fields(), Payload(0)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hybridmap::client
