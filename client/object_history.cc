#include "client/object_history.h"

#include <algorithm>

#include "absl/strings/str_cat.h"

namespace hybridmap::client {

ObjectHistory FoldObjectChanges(const std::vector<MapDiff>& diffs) {
  ObjectHistory history;
  if (diffs.empty()) return history;
  history.since_version = diffs.front().to_version;
  history.version = diffs.back().to_version;
  std::map<std::string, ObjectVersions> seen;  // every object ever seen, present or not
  std::map<std::string, bool> present;
  for (const MapDiff& diff : diffs) {
    for (const ObjectChange& change : diff.objects) {
      if (change.kind == ChangeKind::kRemoved) {
        present[change.object_id] = false;
        continue;
      }
      auto [it, added] = seen.try_emplace(change.object_id);
      if (added) it->second.first_version = diff.to_version;
      it->second.changed_in.push_back(diff.to_version);
      present[change.object_id] = true;
    }
  }
  for (auto& [id, versions] : seen) {
    if (present[id]) history.objects.emplace(id, std::move(versions));
  }
  return history;
}

absl::StatusOr<ObjectHistory> FetchObjectHistory(Client& client, const std::string& map_id,
                                                 int64_t version) {
  absl::StatusOr<MapInfo> info = client.GetMapInfo(map_id);
  if (!info.ok()) return info.status();
  const int64_t last = version == 0 ? info->version : version;
  std::vector<int64_t> kept;
  for (const VersionInfo& v : info->versions) {
    if (v.version <= last) kept.push_back(v.version);
  }
  std::sort(kept.begin(), kept.end());
  if (kept.empty() || kept.back() != last) {
    return absl::OutOfRangeError(
        absl::StrCat("version ", last, " of map ", map_id, " is not kept"));
  }
  std::vector<MapDiff> diffs;
  int64_t from = 0;  // the empty map
  for (const int64_t to : kept) {
    DiffQuery query;
    query.map_id = map_id;
    query.from_version = from;
    query.to_version = to;
    query.layers = {core::Layer::kObjects};
    query.lods = {0};
    absl::StatusOr<MapDiff> diff = client.GetDiff(query);
    if (!diff.ok()) return diff.status();
    diffs.push_back(*std::move(diff));
    from = to;
  }
  return FoldObjectChanges(diffs);
}

}  // namespace hybridmap::client
