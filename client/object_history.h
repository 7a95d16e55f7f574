// When the recognised objects of a map were seen: for each object at a version, the kept version
// it first appeared in and the versions that changed it, from GetDiff's object changes between
// consecutive kept versions (query.proto). What the viewer shows on a click (docs/web.md).
#ifndef HYBRIDMAP_CLIENT_OBJECT_HISTORY_H_
#define HYBRIDMAP_CLIENT_OBJECT_HISTORY_H_

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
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

// The history of the objects of `map_id` at `version` (0: latest) over the kept versions up to
// it that GetMapInfo lists (the newest 1000): one GetDiff per version, objects layer only. The
// server's status (NOT_FOUND unknown map, OUT_OF_RANGE a version not kept).
absl::StatusOr<ObjectHistory> FetchObjectHistory(Client& client, const std::string& map_id,
                                                 int64_t version);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_OBJECT_HISTORY_H_
