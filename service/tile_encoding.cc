#include "service/tile_encoding.h"

#include <google/protobuf/io/coded_stream.h>
#include <grpcpp/support/slice.h>

#include <string>

#include "core/draco_codec.h"
#include "engine/map_worker.h"
#include "proto/wire.h"

namespace hybridmap::service {
namespace {

// Protobuf wire format: a field's key is (field number << 3) | wire type; 2 = length-delimited.
constexpr uint32_t kLengthDelimited = 2;
constexpr uint32_t Tag(int field) { return (static_cast<uint32_t>(field) << 3) | kLengthDelimited; }
static_assert(v1::TilePart::kDataFieldNumber == 8, "TilePart.data");
static_assert(v1::RegionMessage::kPartFieldNumber == 2, "RegionMessage.part");

void AppendVarint(uint64_t value, std::string* out) {
  uint8_t bytes[10];  // a 64-bit varint takes at most 10 bytes
  const uint8_t* end = google::protobuf::io::CodedOutputStream::WriteVarint64ToArray(value, bytes);
  out->append(reinterpret_cast<const char*>(bytes), static_cast<size_t>(end - bytes));
}

// Every field but `data`.
void HeadToProto(const storage::TileData& tile, uint32_t index, core::Version version,
                 v1::TilePart* out) {
  const storage::TilePart& part = tile.parts[index];
  wire::ToProto(tile.key, out->mutable_key());
  out->set_version(version);
  out->set_written_in_version(tile.written_in);
  out->set_content_hash(tile.content_hash);
  out->set_part_index(index);
  out->set_part_count(static_cast<uint32_t>(tile.parts.size()));
  out->mutable_encoding()->set_codec(part.codec);
  out->mutable_encoding()->set_codec_version(part.codec_version);
  out->mutable_encoding()->set_point_count(part.point_count);
  // Every points tile is written by the map workers at one quantisation (its error bound is
  // PointCloudEncoding's); the hybrid layers' records carry their own (docs/hybrid_map_format.md).
  if (tile.key.layer == core::Layer::kPoints && part.codec == core::kDracoCodecName) {
    out->mutable_encoding()->set_quantization_bits(engine::kTileQuantizationBits);
  }
}

// The slice's reference to the tile whose payload it points into.
void ReleaseTile(void* tile) {
  delete static_cast<std::shared_ptr<const storage::TileData>*>(tile);
}

}  // namespace

void PartToProto(const storage::TileData& tile, uint32_t index, core::Version version,
                 v1::TilePart* out) {
  HeadToProto(tile, index, version, out);
  out->set_data(tile.parts[index].payload);
}

void EncodeTilePart(const std::shared_ptr<const storage::TileData>& tile, uint32_t index,
                    core::Version version, bool in_region, grpc::ByteBuffer* out) {
  v1::TilePart head;
  HeadToProto(*tile, index, version, &head);
  const std::string& payload = tile->parts[index].payload;
  const size_t head_bytes = head.ByteSizeLong();
  const size_t data_bytes =
      1 + google::protobuf::io::CodedOutputStream::VarintSize64(payload.size()) + payload.size();
  std::string prefix;
  prefix.reserve(head_bytes + 24);
  if (in_region) {
    AppendVarint(Tag(v1::RegionMessage::kPartFieldNumber), &prefix);
    AppendVarint(head_bytes + data_bytes, &prefix);
  }
  head.AppendToString(&prefix);
  AppendVarint(Tag(v1::TilePart::kDataFieldNumber), &prefix);
  AppendVarint(payload.size(), &prefix);
  grpc::Slice slices[2] = {
      grpc::Slice(prefix),
      grpc::Slice(const_cast<char*>(payload.data()), payload.size(), &ReleaseTile,
                  new std::shared_ptr<const storage::TileData>(tile))};
  grpc::ByteBuffer buffer(slices, payload.empty() ? 1 : 2);
  out->Swap(&buffer);
}

}  // namespace hybridmap::service
