#include "core/draco_codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>

namespace hybridmap::core {
namespace {

PointCloud RandomCloud(size_t n, bool with_intensity, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> xy(-15.0f, 15.0f);
  std::uniform_real_distribution<float> z(0.0f, 3.0f);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  PointCloud cloud;
  for (size_t i = 0; i < n; ++i) {
    cloud.points.emplace_back(xy(rng), xy(rng), z(rng));
    if (with_intensity) cloud.intensity.push_back(unit(rng));
  }
  return cloud;
}

// Every decoded point lies within the quantisation bound of its original. With the kd-tree coder
// the order changes, so match each decoded point to its nearest original via a sort on a grid key.
void ExpectWithinBound(const PointCloud& original, const PointCloud& decoded, int bits,
                       bool same_order) {
  ASSERT_EQ(decoded.size(), original.size());
  const double bound = DracoQuantizationBound(ComputeBounds(original).LargestExtent(), bits);
  // float rounding of the dequantised value adds a few ulps at 15 m
  const double tolerance = bound + 4e-6;
  if (same_order) {
    double worst = 0.0;
    for (size_t i = 0; i < original.size(); ++i) {
      const double err =
          (original.points[i] - decoded.points[i]).cast<double>().cwiseAbs().maxCoeff();
      worst = std::max(worst, err);
    }
    EXPECT_LE(worst, tolerance) << "bound " << bound;
    EXPECT_GT(worst, 0.0) << "quantisation should change something";
    return;
  }
  // Unordered: for each decoded point there must be an original within the bound. Brute force on
  // a small cloud is fine (this is a test).
  std::vector<bool> used(original.size(), false);
  for (const Eigen::Vector3f& d : decoded.points) {
    bool found = false;
    for (size_t j = 0; j < original.size(); ++j) {
      if (used[j]) continue;
      if ((original.points[j] - d).cast<double>().cwiseAbs().maxCoeff() <= tolerance) {
        used[j] = true;
        found = true;
        break;
      }
    }
    ASSERT_TRUE(found) << "decoded point " << d.transpose() << " has no original within " << bound;
  }
}

TEST(DracoCodecTest, SequentialRoundTripKeepsOrderWithinBound) {
  for (int bits : {8, 11, 14, 18}) {
    const PointCloud cloud = RandomCloud(5000, false, 7 + bits);
    DracoEncodeOptions options;
    options.quantization_bits = bits;
    options.preserve_order = true;
    auto encoded = EncodeDraco(cloud, options);
    ASSERT_TRUE(encoded.ok()) << encoded.status();
    EXPECT_EQ(encoded->point_count, cloud.size());
    EXPECT_EQ(encoded->codec, "draco");
    auto decoded = DecodeDraco(encoded->bytes, DracoDecodeLimits{});
    ASSERT_TRUE(decoded.ok()) << decoded.status();
    ExpectWithinBound(cloud, *decoded, bits, /*same_order=*/true);
  }
}

TEST(DracoCodecTest, KdTreeRoundTripWithinBoundAndSmaller) {
  const PointCloud cloud = RandomCloud(3000, false, 42);
  DracoEncodeOptions kd;
  kd.quantization_bits = 12;
  DracoEncodeOptions seq = kd;
  seq.preserve_order = true;
  auto a = EncodeDraco(cloud, kd);
  auto b = EncodeDraco(cloud, seq);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_LT(a->bytes.size(), b->bytes.size());
  auto decoded = DecodeDraco(a->bytes, DracoDecodeLimits{});
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ExpectWithinBound(cloud, *decoded, 12, /*same_order=*/false);
}

TEST(DracoCodecTest, IntensityRoundTrip) {
  const PointCloud cloud = RandomCloud(2000, true, 3);
  DracoEncodeOptions options;
  options.preserve_order = true;
  options.intensity_quantization_bits = 10;
  auto encoded = EncodeDraco(cloud, options);
  ASSERT_TRUE(encoded.ok()) << encoded.status();
  EXPECT_TRUE(encoded->has_intensity);
  auto decoded = DecodeDraco(encoded->bytes, DracoDecodeLimits{});
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ASSERT_EQ(decoded->intensity.size(), cloud.size());
  const double bound = DracoQuantizationBound(1.0, 10) + 1e-6;
  for (size_t i = 0; i < cloud.size(); ++i) {
    ASSERT_NEAR(decoded->intensity[i], cloud.intensity[i], bound) << i;
  }
}

TEST(DracoCodecTest, HeaderReportsClaimedCountAndVersion) {
  const PointCloud cloud = RandomCloud(777, false, 5);
  auto encoded = EncodeDraco(cloud, DracoEncodeOptions{});
  ASSERT_TRUE(encoded.ok());
  auto header = InspectDraco(encoded->bytes, DracoDecodeLimits{});
  ASSERT_TRUE(header.ok()) << header.status();
  EXPECT_EQ(header->num_points, 777u);
  EXPECT_FALSE(header->sequential);
  EXPECT_EQ(header->Version(), encoded->codec_version);
}

TEST(DracoCodecTest, RefusesBadPayloads) {
  const PointCloud cloud = RandomCloud(1000, false, 9);
  auto encoded = EncodeDraco(cloud, DracoEncodeOptions{});
  ASSERT_TRUE(encoded.ok());
  const DracoDecodeLimits limits;

  EXPECT_EQ(DecodeDraco("", limits).status().code(), absl::StatusCode::kInvalidArgument);
  // Truncated at every length from 1 byte up to just short of complete: never accepted.
  for (size_t len = 1; len < encoded->bytes.size(); len += 7) {
    auto r = DecodeDraco(absl::string_view(encoded->bytes).substr(0, len), limits);
    EXPECT_FALSE(r.ok()) << "truncated to " << len;
  }
  // Random bytes.
  std::mt19937_64 rng(1);
  for (int trial = 0; trial < 200; ++trial) {
    std::string junk(64 + trial * 13, '\0');
    for (char& c : junk) c = static_cast<char>(rng());
    if (trial % 2 == 0) std::memcpy(junk.data(), "DRACO", 5);
    EXPECT_FALSE(DecodeDraco(junk, limits).ok());
  }
  // Claims more points than the bytes can hold.
  std::string inflated = encoded->bytes;
  const int32_t huge = 100'000'000;
  std::memcpy(inflated.data() + 11, &huge, 4);
  DracoDecodeLimits generous;
  generous.max_points = 200'000'000;
  auto r = DecodeDraco(inflated, generous);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("can hold at most"), std::string::npos) << r.status();
  // Over the per-scan cap.
  DracoDecodeLimits small;
  small.max_points = 500;
  EXPECT_EQ(DecodeDraco(encoded->bytes, small).status().code(),
            absl::StatusCode::kResourceExhausted);
  small = DracoDecodeLimits{};
  small.max_bytes = 100;
  EXPECT_EQ(DecodeDraco(encoded->bytes, small).status().code(),
            absl::StatusCode::kResourceExhausted);
}

// Found by fuzz_draco_scan (fuzz/corpus/fuzz_draco_scan/regress_draco_kdtree_13gb_alloc.drc): a
// 64-byte kd-tree payload claiming 2 points for which Draco 1.5.5's decoder asks for 13.5 GB
// (KdTreeAttributesDecoder::DecodeDataNeededByPortableTransforms; google/draco issues 1100 and
// 1105 are in the same code). In-process that is std::bad_alloc or the OOM killer; isolated, it
// is an error of this payload.
TEST(DracoCodecTest, IsolatedDecodeSurvivesADecoderAskingForGigabytes) {
  const std::string payload(
      "\x44\x52\x41\x43\x4f\x02\x00\x00\x01\x00\x03\x02\x00\x00\x00\x01\x01\x00\x09\x03\x00\x00"
      "\x00\x00\x00\x00\x41\x43\x4f\x02\x00\x00\x01\x00\x03\x02\x00\x00\x00\x01\x01\x00\x09\x00"
      "\x00\x00\xd5\x13\x03\xed\x01\xff\xff\x01\x01\x01\xa6\xff\x00\x10\x01\x01\x01\x00",
      64);
  ASSERT_TRUE(InspectDraco(payload, {}).ok());  // the header alone looks fine
  const absl::StatusOr<PointCloud> cloud = DecodeDracoIsolated(payload, {});
  EXPECT_EQ(cloud.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(cloud.status().message().find("Draco's decoder"), absl::string_view::npos)
      << cloud.status();
}

TEST(DracoCodecTest, IsolatedDecodeAnswersAsDecodeDraco) {
  for (bool with_intensity : {false, true}) {
    PointCloud cloud = RandomCloud(500, with_intensity, 3);
    auto encoded = EncodeDraco(cloud, DracoEncodeOptions{});
    ASSERT_TRUE(encoded.ok());
    const absl::StatusOr<PointCloud> direct = DecodeDraco(encoded->bytes, {});
    const absl::StatusOr<PointCloud> isolated = DecodeDracoIsolated(encoded->bytes, {});
    ASSERT_TRUE(direct.ok() && isolated.ok()) << isolated.status();
    ASSERT_EQ(isolated->size(), direct->size());
    EXPECT_EQ(isolated->has_intensity(), with_intensity);
    for (size_t i = 0; i < direct->size(); ++i) {
      ASSERT_EQ(isolated->points[i], direct->points[i]) << i;
      if (with_intensity) {
        ASSERT_EQ(isolated->intensity[i], direct->intensity[i]) << i;
      }
    }
  }
  // A refusal from inside the decoder comes back with its code and message.
  std::string corrupt = EncodeDraco(RandomCloud(500, false, 4), DracoEncodeOptions{})->bytes;
  corrupt.resize(corrupt.size() / 2);
  const absl::StatusOr<PointCloud> direct = DecodeDraco(corrupt, {});
  const absl::StatusOr<PointCloud> isolated = DecodeDracoIsolated(corrupt, {});
  EXPECT_EQ(isolated.status(), direct.status());
}

TEST(DracoCodecTest, EncodeRefusesBadInput) {
  EXPECT_FALSE(EncodeDraco(PointCloud{}, DracoEncodeOptions{}).ok());
  PointCloud cloud = RandomCloud(10, false, 1);
  cloud.points[3].x() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(EncodeDraco(cloud, DracoEncodeOptions{}).status().code(),
            absl::StatusCode::kInvalidArgument);
  cloud = RandomCloud(10, false, 1);
  DracoEncodeOptions bad;
  bad.quantization_bits = 31;
  EXPECT_FALSE(EncodeDraco(cloud, bad).ok());
  cloud.intensity = {1.0f};
  EXPECT_FALSE(EncodeDraco(cloud, DracoEncodeOptions{}).ok());
}

}  // namespace
}  // namespace hybridmap::core
