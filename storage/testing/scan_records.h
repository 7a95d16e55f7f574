// Test helpers for the store tests: scans with every field set, and their comparison.
#ifndef HYBRIDMAP_STORAGE_TESTING_SCAN_RECORDS_H_
#define HYBRIDMAP_STORAGE_TESTING_SCAN_RECORDS_H_

#include <cstdint>
#include <memory>
#include <random>
#include <string>

#include "gtest/gtest.h"
#include "storage/map_store.h"

namespace hybridmap::storage::testing {

inline constexpr double kPoseTolerance = 1e-12;

inline std::string RandomBytes(size_t size, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string bytes(size, '\0');
  for (char& c : bytes) c = static_cast<char>(rng() & 0xff);
  return bytes;
}

inline core::Pose MakePose(double x, double y, double z, double yaw) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(x, y, z);
  pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                                     Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitX()));
  return pose;
}

inline ScanRecord MakeScan(const std::string& map, const std::string& robot,
                           const std::string& session, uint64_t seq, size_t payload_bytes = 1000,
                           uint32_t point_count = 100) {
  ScanRecord scan;
  scan.map_name = map;
  scan.robot_name = robot;
  scan.session_name = session;
  scan.seq = seq;
  scan.stamp_ns = 1'700'000'000'000'000'000 + static_cast<int64_t>(seq) * 100'000'000;
  scan.sensor_kind = 2;
  scan.odom_pose = MakePose(1.0 / 3.0 + static_cast<double>(seq), -2.718281828459045, 0.5,
                            0.7 + 0.01 * static_cast<double>(seq));
  scan.extrinsic = MakePose(0.12345678901234567, 0.0, 1.1, -1.2);
  scan.codec = "draco";
  scan.codec_version = "2.2";
  scan.point_count = point_count;
  scan.quantization_bits = 14;
  scan.has_intensity = (seq % 2) == 0;
  scan.payload_crc32 = 0xdeadbeefu - static_cast<uint32_t>(seq);
  scan.payload = RandomBytes(payload_bytes, static_cast<uint32_t>(seq));
  return scan;
}

inline void ExpectPoseNear(const core::Pose& actual, const core::Pose& expected) {
  EXPECT_NEAR((actual.translation - expected.translation).norm(), 0.0, kPoseTolerance);
  EXPECT_NEAR((actual.rotation.coeffs() - expected.rotation.coeffs()).norm(), 0.0, kPoseTolerance);
}

inline void ExpectSameScan(const ScanRecord& actual, const ScanRecord& expected,
                           bool with_payload) {
  EXPECT_EQ(actual.map_name, expected.map_name);
  EXPECT_EQ(actual.robot_name, expected.robot_name);
  EXPECT_EQ(actual.session_name, expected.session_name);
  EXPECT_EQ(actual.seq, expected.seq);
  EXPECT_EQ(actual.stamp_ns, expected.stamp_ns);
  EXPECT_EQ(actual.sensor_kind, expected.sensor_kind);
  ExpectPoseNear(actual.odom_pose, expected.odom_pose);
  ExpectPoseNear(actual.extrinsic, expected.extrinsic);
  EXPECT_EQ(actual.codec, expected.codec);
  EXPECT_EQ(actual.codec_version, expected.codec_version);
  EXPECT_EQ(actual.point_count, expected.point_count);
  EXPECT_EQ(actual.quantization_bits, expected.quantization_bits);
  EXPECT_EQ(actual.has_intensity, expected.has_intensity);
  EXPECT_EQ(actual.payload_crc32, expected.payload_crc32);
  EXPECT_EQ(actual.own_odom_frame, expected.own_odom_frame);
  if (with_payload) {
    EXPECT_TRUE(actual.payload == expected.payload) << "payload differs";
  } else {
    EXPECT_TRUE(actual.payload.empty());
  }
}

// The scans stored in `map` (GetMapStats); 0 after a failed expectation.
inline uint64_t ScanCount(MapStore* store, const std::string& map = "lab") {
  auto stats = store->GetMapStats(map);
  EXPECT_TRUE(stats.ok()) << stats.status();
  return stats.ok() ? stats->scans : 0;
}

// `store` with map "lab" ("the lab") created; nullptr stays nullptr.
inline std::unique_ptr<MapStore> WithLabMap(std::unique_ptr<MapStore> store) {
  if (store != nullptr) {
    EXPECT_TRUE(store->CreateMap("lab", "the lab").ok());
  }
  return store;
}

}  // namespace hybridmap::storage::testing

#endif  // HYBRIDMAP_STORAGE_TESTING_SCAN_RECORDS_H_
