#include "proto/wire.h"

#include <gtest/gtest.h>

namespace hybridmap::wire {
namespace {

TEST(WireTest, PayloadCrc32MatchesTheCheckValue) {
  EXPECT_EQ(PayloadCrc32("123456789"), 0xCBF43926u);  // CRC-32/ISO-HDLC check value
  EXPECT_EQ(PayloadCrc32(""), 0u);
}

TEST(WireTest, PoseRoundTripsAndAbsentRotationIsIdentity) {
  core::Pose pose;
  pose.translation = {1.5, -2.25, 0.75};
  pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  v1::Pose proto;
  ToProto(pose, &proto);
  const core::Pose back = FromProto(proto);
  EXPECT_EQ(back.translation, pose.translation);
  EXPECT_LT(back.rotation.angularDistance(pose.rotation), 1e-12);
  v1::Pose no_rotation;
  no_rotation.mutable_translation()->set_x(2.0);
  EXPECT_TRUE(FromProto(no_rotation).rotation.isApprox(Eigen::Quaterniond::Identity()));
  EXPECT_EQ(FromProto(no_rotation).translation.x(), 2.0);
}

TEST(WireTest, TileKeyRoundTripsAndBadKeysNameTheField) {
  core::TileKey key{core::Layer::kPoints, 2, -3, 4, 0};
  v1::TileKey proto;
  ToProto(key, &proto);
  EXPECT_EQ(proto.layer(), "points");
  auto back = FromProto(proto, "key");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(*back, key);
  proto.set_layer("lasagna");
  auto bad_layer = FromProto(proto, "key");
  EXPECT_EQ(bad_layer.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad_layer.status().message().find("key.layer \"lasagna\""), std::string::npos);
  proto.set_layer("points");
  proto.set_lod(9);
  auto bad_lod = FromProto(proto, "key");
  EXPECT_EQ(bad_lod.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad_lod.status().message().find("key.lod 9"), std::string::npos);
}

}  // namespace
}  // namespace hybridmap::wire
