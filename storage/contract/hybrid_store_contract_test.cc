// MapStore contract, every backend: uploaded models and the hybrid pass's state (SQLite schema
// v3), requested rebuilds (v4).
#include <gtest/gtest.h>

#include "storage/contract/store_harness.h"

namespace hybridmap::storage {
namespace {

ModelRecord Model(const std::string& id, size_t bytes = 200) {
  ModelRecord m;
  m.model_id = id;
  m.class_name = "chair";
  m.vertices = 8;
  m.triangles = 12;
  m.size_m = {0.5, 0.4, 0.9};
  m.mesh = std::string(bytes, 'p');
  return m;
}

TilePart Part() {
  TilePart p;
  p.codec = "test";
  p.codec_version = "1";
  p.point_count = 1;
  p.payload = "xyz";
  return p;
}

class HybridStoreTest : public testing::StoreContractTest {
 protected:
  void SetUp() override {
    StoreContractTest::SetUp();
    if (IsSkipped() || HasFatalFailure()) return;
    ASSERT_TRUE(store_->CreateMap("lab", "").ok());
  }
  // A commit of one tile of `layer`; returns the version. `rebuild_ns`: the request a hybrid
  // pass answers.
  core::Version Commit(core::Layer layer, core::Version hybrid_source = 0, int64_t rebuild_ns = 0) {
    VersionCommit c;
    c.map_name = "lab";
    c.cause = hybrid_source ? "hybrid pass" : "scans registered";
    TileWrite t;
    t.key.layer = layer;
    t.key.ix = static_cast<int32_t>(next_++);
    t.parts = {Part()};
    c.put_tiles = {t};
    c.hybrid_source_version = hybrid_source;
    c.hybrid_rebuild_ns = rebuild_ns;
    auto v = store_->CommitVersion(c);
    EXPECT_TRUE(v.ok()) << v.status();
    return v.value_or(-1);
  }
  HybridState State() {
    auto s = store_->GetHybridState("lab");
    EXPECT_TRUE(s.ok()) << s.status();
    return s.value_or(HybridState{});
  }

  int next_ = 0;
};

TEST_P(HybridStoreTest, ModelsArePutListedAndRefusedWithReasons) {
  ASSERT_TRUE(store_->PutModel("lab", Model("b_chair"), false).ok());
  ASSERT_TRUE(store_->PutModel("lab", Model("a_table", 300), false).ok());
  auto again = store_->PutModel("lab", Model("b_chair"), false);
  EXPECT_EQ(again.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_NE(again.message().find("b_chair"), std::string::npos);
  ModelRecord replaced = Model("b_chair", 123);
  replaced.class_name = "stool";
  ASSERT_TRUE(store_->PutModel("lab", replaced, true).ok());

  auto list = store_->ListModels("lab", false);
  ASSERT_TRUE(list.ok()) << list.status();
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].model_id, "a_table");
  EXPECT_EQ((*list)[0].mesh_bytes, 300u);
  EXPECT_TRUE((*list)[0].mesh.empty());
  EXPECT_EQ((*list)[1].class_name, "stool");
  EXPECT_EQ((*list)[1].size_m, Eigen::Vector3d(0.5, 0.4, 0.9));
  EXPECT_GT((*list)[1].uploaded_ns, 0);
  auto one = store_->GetModel("lab", "b_chair");
  ASSERT_TRUE(one.ok());
  EXPECT_EQ(one->mesh, std::string(123, 'p'));
  EXPECT_EQ(store_->GetModel("lab", "nope").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->ListModels("nomap", false).status().code(), absl::StatusCode::kNotFound);

  ModelRecord bad = Model("");
  EXPECT_EQ(store_->PutModel("lab", bad, false).code(), absl::StatusCode::kInvalidArgument);
  bad = Model(std::string(65, 'x'));
  EXPECT_EQ(store_->PutModel("lab", bad, false).code(), absl::StatusCode::kInvalidArgument);
  bad = Model("big", kMaxModelMeshBytes + 1);
  EXPECT_EQ(store_->PutModel("lab", bad, false).code(), absl::StatusCode::kResourceExhausted);
  bad = Model("obj");
  bad.mesh_format = "obj";
  EXPECT_EQ(store_->PutModel("lab", bad, false).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(store_->PutModel("nomap", Model("x"), false).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->ListModels("lab", true)->size(), 2u);
}

TEST_P(HybridStoreTest, HybridVersionFollowsPassesAndRegistrations) {
  EXPECT_EQ(State().hybrid_version, 0);
  EXPECT_FALSE(State().current());
  const core::Version v1 = Commit(core::Layer::kPoints);
  EXPECT_EQ(State().latest_version, v1);
  EXPECT_FALSE(State().current());

  // A pass over v1 that commits v2 with nothing in between: v2 is complete and current.
  const core::Version v2 = Commit(core::Layer::kStructure, v1);
  HybridState s = State();
  EXPECT_EQ(s.source_version, v1);
  EXPECT_EQ(s.pass_version, v2);
  EXPECT_EQ(s.hybrid_version, v2);
  EXPECT_EQ(s.passes, 1u);
  EXPECT_TRUE(s.current());

  // Registration commits v3; a pass over v3 starts, v4 is registered meanwhile, the pass commits
  // v5: v5 lacks v4's points, so the newest complete version stays v2.
  const core::Version v3 = Commit(core::Layer::kPoints);
  EXPECT_FALSE(State().current());
  Commit(core::Layer::kPoints);
  const core::Version v5 = Commit(core::Layer::kObjects, v3);
  s = State();
  EXPECT_EQ(s.pass_version, v5);
  EXPECT_EQ(s.hybrid_version, v2);
  EXPECT_FALSE(s.current());
  // The next pass over v5 commits v6 directly after it: current again.
  const core::Version v6 = Commit(core::Layer::kMeshes, v5);
  EXPECT_EQ(State().hybrid_version, v6);
  EXPECT_TRUE(State().current());
  EXPECT_EQ(State().passes, 3u);

  // A version without point changes is covered without a commit.
  VersionCommit empty;
  empty.map_name = "lab";
  empty.cause = "settings";
  const core::Version v7 = *store_->CommitVersion(empty);
  EXPECT_FALSE(State().current());
  ASSERT_TRUE(store_->RecordHybridCovered("lab", v7).ok());
  EXPECT_EQ(State().hybrid_version, v7);
  EXPECT_TRUE(State().current());
  EXPECT_EQ(store_->RecordHybridCovered("lab", v7 + 1).code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->RecordHybridCovered("lab", v1).code(), absl::StatusCode::kFailedPrecondition);

  // A pass whose source is behind the recorded one is refused, and nothing is committed.
  VersionCommit stale;
  stale.map_name = "lab";
  stale.cause = "hybrid pass";
  stale.hybrid_source_version = v1;
  EXPECT_EQ(store_->CommitVersion(stale).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(*store_->LatestVersion("lab"), v7);
}

TEST_P(HybridStoreTest, RebuildRequestIsClearedOnlyByThePassThatAnswersIt) {
  EXPECT_EQ(store_->RequestHybridRebuild("nomap").status().code(), absl::StatusCode::kNotFound);
  auto empty = store_->RequestHybridRebuild("lab");
  EXPECT_EQ(empty.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(empty.status().message().find("no version"), std::string::npos) << empty.status();
  EXPECT_EQ(State().rebuild_requested_ns, 0);

  const core::Version v1 = Commit(core::Layer::kPoints);
  const core::Version v2 = Commit(core::Layer::kStructure, v1);
  ASSERT_TRUE(State().current());
  auto at = store_->RequestHybridRebuild("lab");
  ASSERT_TRUE(at.ok()) << at.status();
  EXPECT_EQ(*at, v2);
  const int64_t first = State().rebuild_requested_ns;
  EXPECT_GT(first, 0);
  EXPECT_FALSE(State().current()) << "a pending rebuild is not current";
  EXPECT_EQ(State().hybrid_version, v2) << "the layers at v2 stay readable meanwhile";

  // A second request while a pass answering the first runs: that pass clears nothing.
  ASSERT_TRUE(store_->RequestHybridRebuild("lab").ok());
  const int64_t second = State().rebuild_requested_ns;
  EXPECT_GT(second, first);
  const core::Version v3 = Commit(core::Layer::kStructure, v2, first);
  EXPECT_EQ(State().rebuild_requested_ns, second);
  EXPECT_EQ(State().hybrid_version, v3);
  EXPECT_FALSE(State().current());
  // The pass answering the second request finds nothing to change: covered, and current.
  ASSERT_TRUE(store_->RecordHybridCovered("lab", v3, second).ok());
  EXPECT_EQ(State().rebuild_requested_ns, 0);
  EXPECT_TRUE(State().current());

  // A request made and answered by a committing pass, then a plain pass: nothing left over.
  ASSERT_TRUE(store_->RequestHybridRebuild("lab").ok());
  const core::Version v4 = Commit(core::Layer::kObjects, v3, State().rebuild_requested_ns);
  EXPECT_EQ(State().rebuild_requested_ns, 0);
  EXPECT_EQ(State().hybrid_version, v4);
  EXPECT_TRUE(State().current());
}

TEST_P(HybridStoreTest, StateSurvivesReopen) {
  const core::Version v1 = Commit(core::Layer::kPoints);
  const core::Version v2 = Commit(core::Layer::kStructure, v1);
  ASSERT_TRUE(store_->PutModel("lab", Model("m"), false).ok());
  ASSERT_TRUE(store_->RequestHybridRebuild("lab").ok());
  store_.reset();
  auto store = harness().backend().OpenReader();
  ASSERT_TRUE(store.ok()) << store.status();
  auto s = (*store)->GetHybridState("lab");
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->hybrid_version, v2);
  EXPECT_GT(s->rebuild_requested_ns, 0) << "a pending rebuild survives a restart";
  EXPECT_EQ((*store)->ListModels("lab", false)->size(), 1u);
  EXPECT_EQ(*(*store)->SchemaVersion(), harness().schema_version());
}

INSTANTIATE_STORE_CONTRACT(HybridStoreTest);

}  // namespace
}  // namespace hybridmap::storage
