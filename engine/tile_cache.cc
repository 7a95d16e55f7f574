#include "engine/tile_cache.h"

#include <utility>

namespace hybridmap::engine {

size_t TileCache::PayloadBytes(const storage::TileData& tile) {
  size_t bytes = 0;
  for (const storage::TilePart& part : tile.parts) bytes += part.payload.size();
  return bytes;
}

std::shared_ptr<const storage::TileData> TileCache::Find(const std::string& map,
                                                         const storage::TileInfo& info) {
  absl::MutexLock lock(&mu_);
  const auto it = entries_.find(Key{map, info.key, info.written_in, info.content_hash});
  if (it == entries_.end()) {
    ++stats_.misses;
    return nullptr;
  }
  ++stats_.hits;
  lru_.splice(lru_.begin(), lru_, it->second.lru);
  return it->second.tile;
}

void TileCache::Insert(const std::string& map, std::shared_ptr<const storage::TileData> tile) {
  const size_t bytes = PayloadBytes(*tile);
  if (bytes > capacity_bytes_) return;
  Key key{map, tile->key, tile->written_in, tile->content_hash};
  absl::MutexLock lock(&mu_);
  const auto it = entries_.find(key);
  if (it != entries_.end()) {
    lru_.splice(lru_.begin(), lru_, it->second.lru);
    return;
  }
  lru_.push_front(key);
  entries_.emplace(std::move(key), Entry{std::move(tile), bytes, lru_.begin()});
  bytes_ += bytes;
  EvictLocked();
}

void TileCache::EvictLocked() {
  while (bytes_ > capacity_bytes_ && !lru_.empty()) {
    const auto it = entries_.find(lru_.back());
    bytes_ -= it->second.bytes;
    entries_.erase(it);
    lru_.pop_back();
    ++stats_.evictions;
  }
}

void TileCache::Forget(const std::string& map) {
  absl::MutexLock lock(&mu_);
  for (auto it = entries_.begin(); it != entries_.end();) {
    if (std::get<0>(it->first) != map) {
      ++it;
      continue;
    }
    bytes_ -= it->second.bytes;
    lru_.erase(it->second.lru);
    it = entries_.erase(it);
  }
  stats_.entries = entries_.size();
  stats_.bytes = bytes_;
}

TileCacheStats TileCache::stats() const {
  absl::MutexLock lock(&mu_);
  TileCacheStats stats = stats_;
  stats.entries = entries_.size();
  stats.bytes = bytes_;
  return stats;
}

}  // namespace hybridmap::engine
