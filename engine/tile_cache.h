// A bounded cache of encoded tiles (Draco payloads as stored), shared by the Query handlers.
//
// A tile's content never changes once written (copy-on-write store): the entry key is (map, tile
// key, version that wrote it, content hash), so an entry stays valid for every version that sees
// it and a new write simply makes new keys; old entries age out. Eviction is least recently used
// by payload bytes: the cache never holds more than `capacity_bytes` of payload (a tile larger
// than the capacity is not cached).
//
// Thread safety: every method may be called from any thread (one internal mutex, held only for
// map/list updates, never during I/O). Entries are shared_ptr<const>: a reader keeps its tile
// alive while streaming even if it is evicted meanwhile.
#ifndef HYBRIDMAP_ENGINE_TILE_CACHE_H_
#define HYBRIDMAP_ENGINE_TILE_CACHE_H_

#include <cstddef>
#include <cstdint>
#include <list>
#include <map>
#include <memory>
#include <string>
#include <tuple>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "storage/map_store.h"

namespace hybridmap::engine {

inline constexpr size_t kDefaultTileCacheBytes = size_t{256} << 20;

struct TileCacheStats {
  uint64_t hits = 0;
  uint64_t misses = 0;
  uint64_t evictions = 0;
  size_t entries = 0;
  size_t bytes = 0;
};

class TileCache {
 public:
  explicit TileCache(size_t capacity_bytes) : capacity_bytes_(capacity_bytes) {}
  TileCache(const TileCache&) = delete;
  TileCache& operator=(const TileCache&) = delete;

  // The tile described by `info` (its key, written_in and content_hash), or null.
  std::shared_ptr<const storage::TileData> Find(const std::string& map,
                                                const storage::TileInfo& info);
  // Inserts (or refreshes) `tile` and evicts the least recently used entries beyond capacity.
  void Insert(const std::string& map, std::shared_ptr<const storage::TileData> tile);

  // Drops every entry of `map` (it was deleted; its name may come back with new tiles).
  void Forget(const std::string& map);

  TileCacheStats stats() const;
  size_t capacity_bytes() const { return capacity_bytes_; }

  // Payload bytes of a tile (what the capacity counts).
  static size_t PayloadBytes(const storage::TileData& tile);

 private:
  using Key = std::tuple<std::string, core::TileKey, core::Version, uint64_t>;
  struct Entry {
    std::shared_ptr<const storage::TileData> tile;
    size_t bytes = 0;
    std::list<Key>::iterator lru;  // position in lru_ (front = most recent)
  };
  void EvictLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const size_t capacity_bytes_;
  mutable absl::Mutex mu_;
  std::map<Key, Entry> entries_ ABSL_GUARDED_BY(mu_);
  std::list<Key> lru_ ABSL_GUARDED_BY(mu_);
  size_t bytes_ ABSL_GUARDED_BY(mu_) = 0;
  TileCacheStats stats_ ABSL_GUARDED_BY(mu_);
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_TILE_CACHE_H_
