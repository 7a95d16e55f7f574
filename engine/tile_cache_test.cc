#include "engine/tile_cache.h"

#include <memory>
#include <string>

#include "gtest/gtest.h"

namespace hybridmap::engine {
namespace {

std::shared_ptr<const storage::TileData> Tile(int ix, core::Version written_in, size_t bytes) {
  auto tile = std::make_shared<storage::TileData>();
  tile->key.ix = ix;
  tile->written_in = written_in;
  tile->content_hash = static_cast<uint64_t>(ix * 1000 + written_in);
  storage::TilePart part;
  part.payload = std::string(bytes, static_cast<char>('a' + ix));
  tile->parts.push_back(part);
  return tile;
}

storage::TileInfo InfoOf(const storage::TileData& tile) {
  storage::TileInfo info;
  info.key = tile.key;
  info.written_in = tile.written_in;
  info.content_hash = tile.content_hash;
  return info;
}

TEST(TileCacheTest, EvictsLeastRecentlyUsedByBytes) {
  TileCache cache(1000);
  const auto a = Tile(1, 1, 400), b = Tile(2, 1, 400), c = Tile(3, 1, 400);
  cache.Insert("m", a);
  cache.Insert("m", b);
  ASSERT_EQ(cache.Find("m", InfoOf(*a)), a);  // a is now the most recent
  cache.Insert("m", c);                       // 1200 bytes > 1000: evicts b
  EXPECT_EQ(cache.Find("m", InfoOf(*b)), nullptr);
  EXPECT_EQ(cache.Find("m", InfoOf(*a)), a);
  EXPECT_EQ(cache.Find("m", InfoOf(*c)), c);
  const TileCacheStats stats = cache.stats();
  EXPECT_EQ(stats.entries, 2u);
  EXPECT_EQ(stats.bytes, 800u);
  EXPECT_EQ(stats.evictions, 1u);
  EXPECT_EQ(stats.hits, 3u);
  EXPECT_EQ(stats.misses, 1u);
}

TEST(TileCacheTest, KeysIncludeMapVersionAndHashAndOversizedTilesAreNotCached) {
  TileCache cache(1000);
  const auto a = Tile(1, 1, 100);
  cache.Insert("m", a);
  EXPECT_EQ(cache.Find("other", InfoOf(*a)), nullptr);
  storage::TileInfo rewritten = InfoOf(*a);
  rewritten.written_in = 2;
  EXPECT_EQ(cache.Find("m", rewritten), nullptr);
  storage::TileInfo other_hash = InfoOf(*a);
  other_hash.content_hash ^= 1;
  EXPECT_EQ(cache.Find("m", other_hash), nullptr);
  const auto huge = Tile(2, 1, 1001);
  cache.Insert("m", huge);
  EXPECT_EQ(cache.Find("m", InfoOf(*huge)), nullptr);
  EXPECT_EQ(cache.stats().bytes, 100u);
}

// A deleted map's entries go, with their bytes; another map's stay.
TEST(TileCacheTest, ForgetDropsOneMapsEntries) {
  TileCache cache(10'000);
  const auto a = Tile(1, 1, 100), b = Tile(2, 1, 200), c = Tile(3, 1, 300);
  cache.Insert("lab", a);
  cache.Insert("lab", b);
  cache.Insert("depot", c);
  cache.Forget("lab");
  EXPECT_EQ(cache.Find("lab", InfoOf(*a)), nullptr);
  EXPECT_EQ(cache.Find("lab", InfoOf(*b)), nullptr);
  EXPECT_EQ(cache.Find("depot", InfoOf(*c)), c);
  EXPECT_EQ(cache.stats().entries, 1u);
  EXPECT_EQ(cache.stats().bytes, 300u);
  cache.Insert("lab", a);  // the name again: cached afresh
  EXPECT_EQ(cache.Find("lab", InfoOf(*a)), a);
}

}  // namespace
}  // namespace hybridmap::engine
