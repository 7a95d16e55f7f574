#include "service/tile_encoding.h"

#include <google/protobuf/util/message_differencer.h>
#include <grpcpp/support/slice.h>

#include <memory>
#include <random>
#include <string>
#include <vector>

#include "engine/map_worker.h"
#include "gtest/gtest.h"

namespace hybridmap::service {
namespace {

using google::protobuf::util::MessageDifferencer;

std::string Bytes(size_t size, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string bytes(size, '\0');
  for (char& c : bytes) c = static_cast<char>(rng() & 0xff);
  return bytes;
}

// A tile of parts with these payload sizes.
std::shared_ptr<const storage::TileData> Tile(const std::vector<size_t>& sizes) {
  auto tile = std::make_shared<storage::TileData>();
  tile->key.layer = core::Layer::kStructure;
  tile->key.lod = 2;
  tile->key.ix = -3;
  tile->key.iy = 7;
  tile->key.iz = 1;
  tile->written_in = 12;
  tile->content_hash = 0xfedcba9876543210ull;
  for (size_t i = 0; i < sizes.size(); ++i) {
    storage::TilePart part;
    part.codec = "draco";
    part.codec_version = "1.5.6";
    part.point_count = 1000 + static_cast<uint32_t>(i);
    part.payload = Bytes(sizes[i], static_cast<uint32_t>(i + 1));
    tile->parts.push_back(std::move(part));
  }
  return tile;
}

std::vector<grpc::Slice> SlicesOf(const grpc::ByteBuffer& buffer) {
  std::vector<grpc::Slice> slices;
  EXPECT_TRUE(buffer.Dump(&slices).ok());
  return slices;
}

std::string Flatten(const grpc::ByteBuffer& buffer) {
  std::string bytes;
  for (const grpc::Slice& slice : SlicesOf(buffer)) {
    bytes.append(reinterpret_cast<const char*>(slice.begin()), slice.size());
  }
  return bytes;
}

// The encoded bytes parse to exactly the message PartToProto fills, for payload sizes on both
// sides of every varint length boundary, as a TilePart and inside a RegionMessage.
TEST(TileEncodingTest, EncodedPartParsesToThePartToProtoMessage) {
  const std::vector<size_t> sizes = {1, 127, 128, 16383, 16384, 79'500, 1 << 20};
  const auto tile = Tile(sizes);
  for (uint32_t index = 0; index < sizes.size(); ++index) {
    SCOPED_TRACE(sizes[index]);
    v1::TilePart expected;
    PartToProto(*tile, index, /*version=*/15, &expected);
    EXPECT_EQ(expected.data(), tile->parts[index].payload);
    EXPECT_EQ(expected.version(), 15);
    EXPECT_EQ(expected.written_in_version(), 12);
    EXPECT_EQ(expected.part_index(), index);
    EXPECT_EQ(expected.part_count(), sizes.size());
    EXPECT_EQ(expected.content_hash(), 0xfedcba9876543210ull);
    EXPECT_EQ(expected.key().ix(), -3);
    EXPECT_EQ(expected.encoding().point_count(), 1000 + index);
    // A hybrid layer's part: its records carry their own quantisation.
    EXPECT_EQ(expected.encoding().quantization_bits(), 0u);

    grpc::ByteBuffer plain;
    EncodeTilePart(tile, index, 15, /*in_region=*/false, &plain);
    const std::string bytes = Flatten(plain);
    v1::TilePart parsed;
    ASSERT_TRUE(parsed.ParseFromString(bytes));
    EXPECT_TRUE(MessageDifferencer::Equals(parsed, expected)) << parsed.ShortDebugString();
    // The same size as protobuf's own encoding (nothing added, nothing lost).
    EXPECT_EQ(bytes.size(), expected.ByteSizeLong());

    grpc::ByteBuffer wrapped;
    EncodeTilePart(tile, index, 15, /*in_region=*/true, &wrapped);
    v1::RegionMessage region;
    ASSERT_TRUE(region.ParseFromString(Flatten(wrapped)));
    ASSERT_TRUE(region.has_part());
    EXPECT_TRUE(MessageDifferencer::Equals(region.part(), expected));
    v1::RegionMessage expected_region;
    *expected_region.mutable_part() = expected;
    EXPECT_EQ(wrapped.Length(), expected_region.ByteSizeLong());
  }
}

// A points tile's parts say their quantisation, so a client can bound each coordinate's error.
TEST(TileEncodingTest, PointsPartsCarryTheirQuantisation) {
  auto tile = std::make_shared<storage::TileData>(*Tile({100, 200}));
  tile->key.layer = core::Layer::kPoints;
  for (uint32_t index = 0; index < 2; ++index) {
    v1::TilePart part;
    PartToProto(*tile, index, 3, &part);
    EXPECT_EQ(part.encoding().quantization_bits(),
              static_cast<uint32_t>(engine::kTileQuantizationBits));
    grpc::ByteBuffer encoded;
    EncodeTilePart(tile, index, 3, /*in_region=*/false, &encoded);
    v1::TilePart parsed;
    ASSERT_TRUE(parsed.ParseFromString(Flatten(encoded)));
    EXPECT_EQ(parsed.encoding().quantization_bits(),
              static_cast<uint32_t>(engine::kTileQuantizationBits));
  }
}

// The payload is not copied: the buffer's last slice is the tile's own bytes, and the buffer
// keeps the tile alive until it is released.
TEST(TileEncodingTest, PayloadIsReferencedNotCopiedAndKeepsTheTileAlive) {
  auto tile = Tile({79'500, 200});
  const std::weak_ptr<const storage::TileData> watch = tile;
  const char* payload = tile->parts[0].payload.data();
  auto buffer = std::make_unique<grpc::ByteBuffer>();
  EncodeTilePart(tile, 0, 3, /*in_region=*/false, buffer.get());
  std::vector<grpc::Slice> slices = SlicesOf(*buffer);
  ASSERT_EQ(slices.size(), 2u);
  EXPECT_EQ(reinterpret_cast<const char*>(slices[1].begin()), payload);
  EXPECT_EQ(slices[1].size(), 79'500u);
  v1::TilePart message;
  PartToProto(*tile, 0, 3, &message);
  // The first slice: only the fields before the payload.
  EXPECT_EQ(slices[0].size(), message.ByteSizeLong() - 79'500u);

  tile.reset();  // the caller (and the cache) let go: the buffer still holds the tile
  EXPECT_FALSE(watch.expired());
  buffer.reset();
  EXPECT_FALSE(watch.expired());  // `slices` still references the payload
  slices.clear();
  EXPECT_TRUE(watch.expired());
}

}  // namespace
}  // namespace hybridmap::service
