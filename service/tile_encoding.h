// The streamed messages of a tile's parts: v1::TilePart, and the same as wire bytes that reference
// the payload instead of copying it.
//
// A 77 KB payload copied twice per message (into the protobuf `bytes` field, then into gRPC's
// serialised slice) costs about a tenth of the server's CPU per one-tile call. EncodeTilePart
// writes the few fields before `data` into a small slice of their own and hands gRPC the payload
// as a second slice over the bytes the (cached) tile holds, kept alive by a reference to the tile
// until gRPC has sent it: the payload is never copied in user space. Protobuf parsers accept the
// fields in any order, so the bytes parse to exactly the message PartToProto fills.
#ifndef HYBRIDMAP_SERVICE_TILE_ENCODING_H_
#define HYBRIDMAP_SERVICE_TILE_ENCODING_H_

#include <grpcpp/support/byte_buffer.h>

#include <cstdint>
#include <memory>

#include "core/tile_key.h"
#include "hybridmap/v1/query.pb.h"
#include "storage/map_store.h"

namespace hybridmap::service {

// Part `index` of `tile`, streamed at `version` (the version the answer is computed at).
void PartToProto(const storage::TileData& tile, uint32_t index, core::Version version,
                 v1::TilePart* out);

// The same message encoded into *out without copying the payload; `in_region`: wrapped as
// v1::RegionMessage{part = ...} (QueryRegion's stream). `tile` is referenced until gRPC releases
// the buffer.
void EncodeTilePart(const std::shared_ptr<const storage::TileData>& tile, uint32_t index,
                    core::Version version, bool in_region, grpc::ByteBuffer* out);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_TILE_ENCODING_H_
