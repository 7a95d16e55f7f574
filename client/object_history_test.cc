#include "client/object_history.h"

#include <gtest/gtest.h>

namespace hybridmap::client {
namespace {

ObjectChange Change(ChangeKind kind, const std::string& id) {
  ObjectChange c;
  c.kind = kind;
  c.object_id = id;
  return c;
}

MapDiff Diff(int64_t from, int64_t to, std::vector<ObjectChange> objects) {
  MapDiff d;
  d.from_version = from;
  d.to_version = to;
  d.objects = std::move(objects);
  return d;
}

TEST(ObjectHistoryTest, FirstVersionChangesRemovalsAndReAdds) {
  const ObjectHistory h = FoldObjectChanges({
      Diff(0, 3, {Change(ChangeKind::kAdded, "a"), Change(ChangeKind::kAdded, "b")}),
      Diff(3, 5, {}),
      Diff(5, 7,
           {Change(ChangeKind::kChanged, "a"), Change(ChangeKind::kAdded, "c"),
            Change(ChangeKind::kRemoved, "b")}),
      Diff(7, 9, {Change(ChangeKind::kAdded, "b"), Change(ChangeKind::kRemoved, "c")}),
  });
  EXPECT_EQ(h.since_version, 3);
  EXPECT_EQ(h.version, 9);
  ASSERT_EQ(h.objects.size(), 2u);  // c was removed
  EXPECT_EQ(h.objects.at("a").first_version, 3);
  EXPECT_EQ(h.objects.at("a").changed_in, (std::vector<int64_t>{3, 7}));
  EXPECT_EQ(h.objects.at("b").first_version, 3);
  EXPECT_EQ(h.objects.at("b").changed_in, (std::vector<int64_t>{3, 9}));
}

TEST(ObjectHistoryTest, NoDiffsNoObjects) {
  const ObjectHistory h = FoldObjectChanges({});
  EXPECT_TRUE(h.objects.empty());
  EXPECT_EQ(h.version, 0);
}

MapInfo InfoWithVersions(const std::vector<int64_t>& versions, int64_t created_ns = 1) {
  MapInfo info;
  info.summary.map_id = "lab";
  info.summary.created_ns = created_ns;
  for (auto it = versions.rbegin(); it != versions.rend(); ++it) {  // newest first, as listed
    VersionInfo v;
    v.version = *it;
    info.versions.push_back(v);
  }
  info.version = versions.empty() ? 0 : versions.back();
  return info;
}

// A later request fetches only the versions committed since; a map created again under the same
// id is fetched anew; a version not kept is OUT_OF_RANGE; a failed diff is the request's status
// and is not kept.
TEST(ObjectHistoryTest, KeptDiffsAreFetchedOnce) {
  std::vector<DiffQuery> asked;
  absl::Status fail = absl::OkStatus();
  const DiffFetcher fetch = [&](const DiffQuery& q) -> absl::StatusOr<MapDiff> {
    if (!fail.ok()) return fail;
    asked.push_back(q);
    EXPECT_EQ(q.layers, std::vector<core::Layer>{core::Layer::kObjects});
    return Diff(q.from_version, q.to_version,
                {Change(q.from_version == 0 ? ChangeKind::kAdded : ChangeKind::kChanged, "a")});
  };
  ObjectDiffCache cache;
  absl::StatusOr<ObjectHistory> h = FoldKeptVersions(InfoWithVersions({2, 4}), 0, fetch, &cache);
  ASSERT_TRUE(h.ok()) << h.status();
  EXPECT_EQ(asked.size(), 2u);
  EXPECT_EQ(h->objects.at("a").changed_in, (std::vector<int64_t>{2, 4}));

  h = FoldKeptVersions(InfoWithVersions({2, 4, 6}), 0, fetch, &cache);
  ASSERT_TRUE(h.ok()) << h.status();
  ASSERT_EQ(asked.size(), 3u);  // only 4 → 6
  EXPECT_EQ(asked.back().from_version, 4);
  EXPECT_EQ(asked.back().to_version, 6);
  EXPECT_EQ(h->objects.at("a").changed_in, (std::vector<int64_t>{2, 4, 6}));
  EXPECT_EQ(cache.size(), 3u);

  h = FoldKeptVersions(InfoWithVersions({2, 4, 6}), 4, fetch, &cache);  // an older version
  ASSERT_TRUE(h.ok()) << h.status();
  EXPECT_EQ(asked.size(), 3u);
  EXPECT_EQ(h->version, 4);

  h = FoldKeptVersions(InfoWithVersions({2, 4}, /*created_ns=*/2), 0, fetch, &cache);
  ASSERT_TRUE(h.ok()) << h.status();
  EXPECT_EQ(asked.size(), 5u);  // the map was created again: its versions are others

  EXPECT_EQ(FoldKeptVersions(InfoWithVersions({2, 4}), 3, fetch, &cache).status().code(),
            absl::StatusCode::kOutOfRange);
  fail = absl::UnavailableError("server gone");
  EXPECT_EQ(FoldKeptVersions(InfoWithVersions({2, 4, 6, 8}), 0, fetch, &cache).status().code(),
            absl::StatusCode::kUnavailable);
  EXPECT_EQ(cache.size(), 5u);
}

// The cache holds at most max_diffs, dropping the oldest inserted.
TEST(ObjectHistoryTest, TheCacheIsBounded) {
  ObjectDiffCache cache(2);
  for (int64_t to : {1, 2, 3}) cache.Insert({"lab", 1, to - 1, to}, Diff(to - 1, to, {}));
  MapDiff found;
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_FALSE(cache.Find({"lab", 1, 0, 1}, &found));
  ASSERT_TRUE(cache.Find({"lab", 1, 2, 3}, &found));
  EXPECT_EQ(found.to_version, 3);
}

}  // namespace
}  // namespace hybridmap::client
