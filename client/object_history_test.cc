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

}  // namespace
}  // namespace hybridmap::client
