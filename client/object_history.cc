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

bool ObjectDiffCache::Find(const Key& key, MapDiff* diff) const {
  absl::MutexLock lock(&mu_);
  const auto it = diffs_.find(key);
  if (it == diffs_.end()) return false;
  *diff = it->second;
  return true;
}

void ObjectDiffCache::Insert(const Key& key, const MapDiff& diff) {
  absl::MutexLock lock(&mu_);
  if (!diffs_.emplace(key, diff).second) return;
  order_.push_back(key);
  while (diffs_.size() > max_diffs_) {
    diffs_.erase(order_.front());
    order_.pop_front();
  }
}

size_t ObjectDiffCache::size() const {
  absl::MutexLock lock(&mu_);
  return diffs_.size();
}

absl::StatusOr<ObjectHistory> FoldKeptVersions(const MapInfo& info, int64_t version,
                                               const DiffFetcher& get_diff,
                                               ObjectDiffCache* cache) {
  const int64_t last = version == 0 ? info.version : version;
  std::vector<const VersionInfo*> kept;
  for (const VersionInfo& v : info.versions) {
    if (v.version <= last) kept.push_back(&v);
  }
  std::sort(kept.begin(), kept.end(),
            [](const VersionInfo* a, const VersionInfo* b) { return a->version < b->version; });
  if (kept.empty() || kept.back()->version != last) {
    return absl::OutOfRangeError(
        absl::StrCat("version ", last, " of map ", info.summary.map_id, " is not kept"));
  }
  std::vector<MapDiff> diffs;
  int64_t from = 0;  // the empty map
  for (const VersionInfo* to : kept) {
    const ObjectDiffCache::Key key{info.summary.map_id, info.summary.created_ns, from, to->version};
    MapDiff diff;
    if (cache == nullptr || !cache->Find(key, &diff)) {
      DiffQuery query;
      query.map_id = info.summary.map_id;
      query.from_version = from;
      query.to_version = to->version;
      query.layers = {core::Layer::kObjects};
      query.lods = {0};
      absl::StatusOr<MapDiff> fetched = get_diff(query);
      if (!fetched.ok()) return fetched.status();
      diff = *std::move(fetched);
      if (cache != nullptr) cache->Insert(key, diff);
    }
    diffs.push_back(std::move(diff));
    from = to->version;
  }
  return FoldObjectChanges(diffs);
}

absl::StatusOr<ObjectHistory> FetchObjectHistory(Client& client, const std::string& map_id,
                                                 int64_t version, ObjectDiffCache* cache) {
  absl::StatusOr<MapInfo> info = client.GetMapInfo(map_id);
  if (!info.ok()) return info.status();
  return FoldKeptVersions(
      *info, version, [&client](const DiffQuery& query) { return client.GetDiff(query); }, cache);
}

}  // namespace hybridmap::client
