// When the recognised objects of a map were seen: for each object at a version, the kept version
// it first appeared in and the versions that changed it, from GetDiff's object changes between
// consecutive kept versions (query.proto). What the viewer shows on a click (docs/web.md).
#ifndef HYBRIDMAP_CLIENT_OBJECT_HISTORY_H_
#define HYBRIDMAP_CLIENT_OBJECT_HISTORY_H_

#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "client/client.h"

namespace hybridmap::client {

struct ObjectVersions {
  int64_t first_version = 0;        // the first version (of those read) that held the object
  std::vector<int64_t> changed_in;  // versions that added or changed it, ascending, first included
};

struct ObjectHistory {
  int64_t version = 0;        // the version the objects are those of
  int64_t since_version = 0;  // the oldest version read: an object first seen there may be older
  std::map<std::string, ObjectVersions> objects;  // every object at `version`, by id
};

// Folds the object changes of `diffs`, each from a version to the next, ascending (the first
// from the empty map or from an older version, whose objects are then those it adds). An object
// removed and added again keeps its first version; the re-adding version is a change.
ObjectHistory FoldObjectChanges(const std::vector<MapDiff>& diffs);

// The objects-layer diffs between consecutive kept versions, kept for the next request: a
// committed version never changes, so a viewer's later clicks fetch only the versions committed
// since (before, every click cost one GetDiff per kept version: 1000 for a long-lived map). Keyed
// by map, its creation time (a map created again under the same id has other versions of the
// same numbers) and both versions. At most `max_diffs`; beyond, the oldest inserted are dropped.
// Thread-safe.
class ObjectDiffCache {
 public:
  explicit ObjectDiffCache(size_t max_diffs = 4096) : max_diffs_(max_diffs) {}
  // (map id, the map's created_ns, from version, to version)
  using Key = std::tuple<std::string, int64_t, int64_t, int64_t>;
  bool Find(const Key& key, MapDiff* diff) const;
  void Insert(const Key& key, const MapDiff& diff);
  size_t size() const;

 private:
  const size_t max_diffs_;
  mutable absl::Mutex mu_;
  std::map<Key, MapDiff> diffs_ ABSL_GUARDED_BY(mu_);
  std::deque<Key> order_ ABSL_GUARDED_BY(mu_);  // insertion order, for dropping the oldest
};

// GetDiff, or a stand-in for it in tests.
using DiffFetcher = std::function<absl::StatusOr<MapDiff>(const DiffQuery&)>;

// The history of the objects of `info`'s map at `version` (0: latest) over the kept versions up
// to it that `info` lists (GetMapInfo: the newest 1000): one objects-layer diff per version, from
// `cache` when it holds it (optional), else from `get_diff` (then kept in `cache`). OUT_OF_RANGE
// for a version not kept; `get_diff`'s status.
absl::StatusOr<ObjectHistory> FoldKeptVersions(const MapInfo& info, int64_t version,
                                               const DiffFetcher& get_diff,
                                               ObjectDiffCache* cache = nullptr);

// FoldKeptVersions of GetMapInfo(map_id) through `client`. The server's status (NOT_FOUND unknown
// map, OUT_OF_RANGE a version not kept).
absl::StatusOr<ObjectHistory> FetchObjectHistory(Client& client, const std::string& map_id,
                                                 int64_t version, ObjectDiffCache* cache = nullptr);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_OBJECT_HISTORY_H_
