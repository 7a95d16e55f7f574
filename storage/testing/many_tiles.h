// Test helper: a map with very many tiles, written straight through the store, for answers above
// the 4 MiB message limit (docs/query.md "Message size") without registering any scan.
#ifndef HYBRIDMAP_STORAGE_TESTING_MANY_TILES_H_
#define HYBRIDMAP_STORAGE_TESTING_MANY_TILES_H_

#include <cstdint>
#include <string>
#include <utility>

#include "storage/map_store.h"

namespace hybridmap::storage::testing {

// A commit of `count` points tiles at LOD 0 with negative indices: tile i at ix = -1 - i % 1000,
// iy = -1 - (i / 1000) % 100, iz = -1 - i / 100000 (every index a 10-byte varint on the wire, so a
// listed tile is ~63 bytes: 100 000 of them are ~6.3 MB). Each has one 4-byte part (nothing
// decodes it) claiming 1000 + i % 7 points.
inline VersionCommit ManyTilesCommit(const std::string& map, int32_t count) {
  VersionCommit commit;
  commit.map_name = map;
  commit.cause = "test: many tiles";
  commit.put_tiles.reserve(static_cast<size_t>(count));
  for (int32_t i = 0; i < count; ++i) {
    TileWrite tile;
    tile.key.ix = -1 - i % 1000;
    tile.key.iy = -1 - (i / 1000) % 100;
    tile.key.iz = -1 - i / 100'000;
    TilePart part;
    part.codec = "draco";
    part.codec_version = "2.3";
    part.point_count = 1000 + static_cast<uint32_t>(i % 7);
    part.payload.assign(reinterpret_cast<const char*>(&i), sizeof(i));
    tile.parts.push_back(std::move(part));
    commit.put_tiles.push_back(std::move(tile));
  }
  return commit;
}

}  // namespace hybridmap::storage::testing

#endif  // HYBRIDMAP_STORAGE_TESTING_MANY_TILES_H_
