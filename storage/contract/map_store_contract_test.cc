// MapStore contract, every backend: maps, sessions and scans (storage/map_store.h).
#include <chrono>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/contract/store_harness.h"
#include "storage/testing/scan_records.h"

namespace hybridmap::storage {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

using testing::ExpectSameScan;
using testing::MakeScan;
using testing::ScanCount;

class MapStoreContractTest : public testing::StoreContractTest {
 protected:
  // A writer store with map "lab" created.
  std::unique_ptr<MapStore> OpenWithMap() { return testing::WithLabMap(OpenStore()); }
};

TEST_P(MapStoreContractTest, CreateListGetMap) {
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  const int64_t before_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                                std::chrono::system_clock::now().time_since_epoch())
                                .count();
  auto zeta = store->CreateMap("zeta", "second floor");
  ASSERT_TRUE(zeta.ok()) << zeta.status();
  auto alpha = store->CreateMap("alpha", "");
  ASSERT_TRUE(alpha.ok());
  EXPECT_NE(zeta->id, alpha->id);
  EXPECT_GE(zeta->created_ns, before_ns);

  auto maps = store->ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 2u);
  EXPECT_EQ((*maps)[0].name, "alpha");  // ordered by name
  EXPECT_EQ((*maps)[1].name, "zeta");
  EXPECT_EQ((*maps)[1].description, "second floor");
  EXPECT_EQ((*maps)[1].created_ns, zeta->created_ns);

  auto got = store->GetMap("zeta");
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->id, zeta->id);
  EXPECT_EQ(got->description, "second floor");

  const absl::Status taken = store->CreateMap("zeta", "again").status();
  EXPECT_EQ(taken.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_THAT(std::string(taken.message()), HasSubstr("'zeta'"));
  EXPECT_EQ(store->GetMap("zeta")->description, "second floor");
  EXPECT_EQ(store->GetMap("nope").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->GetMapStats("nope").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->CreateMap("", "x").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_P(MapStoreContractTest, InsertedScanReadsBackByteExact) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  ScanRecord scan = MakeScan("lab", "r1", "s1", 1, 300'000);
  scan.payload[0] = '\0';  // embedded NULs must survive
  scan.payload[1] = '\0';
  scan.received_ns = 42;
  auto result = store->InsertScan(scan);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_FALSE(result->duplicate);
  EXPECT_GT(result->scan_id, 0);

  ScanRecord second = MakeScan("lab", "r1", "s1", 2, 0);  // received_ns 0: server clock
  auto result2 = store->InsertScan(second);
  ASSERT_TRUE(result2.ok()) << result2.status();
  EXPECT_GT(result2->scan_id, result->scan_id);

  auto scans = store->ListScans("lab", "", /*with_payload=*/true);
  ASSERT_TRUE(scans.ok()) << scans.status();
  ASSERT_EQ(scans->size(), 2u);
  EXPECT_EQ((*scans)[0].id, result->scan_id);
  EXPECT_EQ((*scans)[0].received_ns, 42);
  ExpectSameScan((*scans)[0], scan, true);
  EXPECT_EQ((*scans)[0].payload.size(), 300'000u);
  ExpectSameScan((*scans)[1], second, true);
  EXPECT_GT((*scans)[1].received_ns, 1'600'000'000'000'000'000);

  auto headers = store->ListScans("lab", "s1", /*with_payload=*/false);
  ASSERT_TRUE(headers.ok());
  ASSERT_EQ(headers->size(), 2u);
  ExpectSameScan((*headers)[0], scan, false);
  EXPECT_EQ(store->ListScans("lab", "other", false).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->ListScans("nope", "", false).status().code(), absl::StatusCode::kNotFound);
}

TEST_P(MapStoreContractTest, ListScansByIdReturnsThoseScansOfTheMapInOrder) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->CreateMap("other", "").ok());
  std::vector<int64_t> ids;
  for (uint64_t seq = 1; seq <= 3; ++seq) {
    auto r = store->InsertScan(MakeScan("lab", "r1", "s1", seq));
    ASSERT_TRUE(r.ok()) << r.status();
    ids.push_back(r->scan_id);
  }
  auto foreign = store->InsertScan(MakeScan("other", "r1", "s9", 1));
  ASSERT_TRUE(foreign.ok()) << foreign.status();
  auto got = store->ListScansById("lab", {ids[2], foreign->scan_id, ids[0], 999'999});
  ASSERT_TRUE(got.ok()) << got.status();
  ASSERT_EQ(got->size(), 2u);  // the other map's scan and the unknown id are skipped
  EXPECT_EQ((*got)[0].id, ids[2]);
  EXPECT_EQ((*got)[0].seq, 3u);
  EXPECT_EQ((*got)[1].id, ids[0]);
  ExpectSameScan((*got)[1], MakeScan("lab", "r1", "s1", 1), /*with_payload=*/true);
  EXPECT_EQ(store->ListScansById("nope", {ids[0]}).status().code(), absl::StatusCode::kNotFound);
}

TEST_P(MapStoreContractTest, DuplicateSeqIsAcknowledgedAndStoredOnce) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  const ScanRecord scan = MakeScan("lab", "r1", "s1", 7);
  auto first = store->InsertScan(scan);
  ASSERT_TRUE(first.ok());
  ScanRecord again = scan;
  again.payload = "different bytes";
  auto second = store->InsertScan(again);
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_TRUE(second->duplicate);
  EXPECT_EQ(second->scan_id, first->scan_id);

  auto scans = store->ListScans("lab", "s1", true);
  ASSERT_TRUE(scans.ok());
  ASSERT_EQ(scans->size(), 1u);
  EXPECT_TRUE((*scans)[0].payload == scan.payload);  // the first upload is kept
  auto stats = store->GetMapStats("lab");
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->payload_bytes, scan.payload.size());
}

TEST_P(MapStoreContractTest, SeqRegressionIsRefusedAndWritesNothing) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "r1", "s1", 5)).ok());
  const absl::Status regression = store->InsertScan(MakeScan("lab", "r1", "s1", 3)).status();
  EXPECT_EQ(regression.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(regression.message()), HasSubstr("last stored seq 5"));
  EXPECT_EQ(ScanCount(store.get()), 1u);
  // Gaps forward are fine; the session's last seq follows.
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "r1", "s1", 9)).ok());
  auto session = store->GetSession("lab", "s1");
  ASSERT_TRUE(session.ok());
  EXPECT_EQ(session->last_seq, 9u);
  EXPECT_EQ(session->scan_count, 2u);
  // Another session has its own sequence.
  EXPECT_TRUE(store->InsertScan(MakeScan("lab", "r1", "s2", 1)).ok());
}

TEST_P(MapStoreContractTest, SessionOfAnotherRobotIsRefusedAndWritesNothing) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "alice", "s1", 1)).ok());
  const absl::Status mismatch = store->InsertScan(MakeScan("lab", "bob", "s1", 2)).status();
  EXPECT_EQ(mismatch.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(mismatch.message()), HasSubstr("'alice'"));
  EXPECT_THAT(std::string(mismatch.message()), HasSubstr("'bob'"));
  auto stats = store->GetMapStats("lab");
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->scans, 1u);
  EXPECT_THAT(stats->robot_names, ElementsAre("alice"));
  // Same session name in another map is another session.
  ASSERT_TRUE(store->CreateMap("hall", "").ok());
  EXPECT_TRUE(store->InsertScan(MakeScan("hall", "bob", "s1", 1)).ok());
}

TEST_P(MapStoreContractTest, SessionKeepsTheOdometryFrameOfItsFirstScan) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  ScanRecord own = MakeScan("lab", "alice", "boot-1", 1);
  own.own_odom_frame = true;
  ASSERT_TRUE(store->InsertScan(own).ok());
  const absl::Status mixed = store->InsertScan(MakeScan("lab", "alice", "boot-1", 2)).status();
  EXPECT_EQ(mixed.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(mixed.message()), HasSubstr("'boot-1'"));
  EXPECT_THAT(std::string(mixed.message()), HasSubstr("own_odom_frame"));
  own.seq = 2;
  ASSERT_TRUE(store->InsertScan(own).ok());
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "alice", "map-frame", 1)).ok());

  auto scans = store->ListScans("lab", "boot-1", /*with_payload=*/true);
  ASSERT_TRUE(scans.ok()) << scans.status();
  ASSERT_EQ(scans->size(), 2u);
  EXPECT_TRUE((*scans)[0].own_odom_frame);
  EXPECT_TRUE((*scans)[1].own_odom_frame);
  auto session = store->GetSession("lab", "boot-1");
  ASSERT_TRUE(session.ok()) << session.status();
  EXPECT_TRUE(session->own_odom_frame);
  EXPECT_EQ(session->scan_count, 2u);
  auto other = store->GetSession("lab", "map-frame");
  ASSERT_TRUE(other.ok()) << other.status();
  EXPECT_FALSE(other->own_odom_frame);
}

// A session keeps the fingerprint and the owner of its first scan, advances by at most
// kMaxSeqAdvance seqs a scan, and says where its first gap is.
TEST_P(MapStoreContractTest, SessionKeepsItsFingerprintAndOwnerAndAdvancesWithinTheWindow) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  ScanRecord first = MakeScan("lab", "r1", "run", 1);
  first.session_fingerprint = "ab12";
  first.session_owner = "token-a";
  ASSERT_TRUE(store->InsertScan(first).ok());

  ScanRecord other_recording = MakeScan("lab", "r1", "run", 2);
  other_recording.session_fingerprint = "cd34";
  other_recording.session_owner = "token-a";
  const absl::Status refused = store->InsertScan(other_recording).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(refused.message(),
            "session 'run' of map 'lab' holds another recording (fingerprint ab12, this scan's "
            "cd34); upload this one as a new session");
  ScanRecord other_owner = MakeScan("lab", "r1", "run", 2);
  other_owner.session_owner = "token-b";
  const absl::Status denied = store->InsertScan(other_owner).status();
  EXPECT_EQ(denied.code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(denied.message(),
            "session 'run' of map 'lab' was opened by token 'token-a'; token 'token-b' cannot "
            "upload to it (start a new session)");

  ScanRecord jump = MakeScan("lab", "r1", "run", 1 + kMaxSeqAdvance + 1);
  jump.session_owner = "token-a";
  EXPECT_EQ(store->InsertScan(jump).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(store->InsertScan(MakeScan("lab", "r1", "fresh", kMaxSeqAdvance + 1)).status().code(),
            absl::StatusCode::kInvalidArgument);
  ScanRecord far = MakeScan("lab", "r1", "run", 1 + kMaxSeqAdvance);  // the edge of the window
  far.session_owner = "token-a";
  ASSERT_TRUE(store->InsertScan(far).ok());

  auto session = store->GetSession("lab", "run");
  ASSERT_TRUE(session.ok()) << session.status();
  EXPECT_EQ(session->fingerprint, "ab12");
  EXPECT_EQ(session->owner, "token-a");
  EXPECT_EQ(session->scan_count, 2u);
  EXPECT_EQ(session->last_seq, 1 + kMaxSeqAdvance);
  EXPECT_EQ(session->first_missing_seq, 2u);
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "r1", "gapless", 1)).ok());
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "r1", "gapless", 2)).ok());
  auto gapless = store->GetSession("lab", "gapless");
  ASSERT_TRUE(gapless.ok()) << gapless.status();
  EXPECT_EQ(gapless->first_missing_seq, 3u);
  EXPECT_EQ(gapless->owner, "");
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "r1", "late", 2)).ok());
  auto late = store->GetSession("lab", "late");
  ASSERT_TRUE(late.ok()) << late.status();
  EXPECT_EQ(late->first_missing_seq, 1u);
}

TEST_P(MapStoreContractTest, UnknownMapAndBadInputWriteNothing) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(store->InsertScan(MakeScan("nope", "r1", "s1", 1)).status().code(),
            absl::StatusCode::kNotFound);
  ScanRecord nan_pose = MakeScan("lab", "r1", "s1", 1);
  nan_pose.odom_pose.translation.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(store->InsertScan(nan_pose).status().code(), absl::StatusCode::kInvalidArgument);
  ScanRecord huge_seq = MakeScan("lab", "r1", "s1", std::numeric_limits<uint64_t>::max());
  EXPECT_EQ(store->InsertScan(huge_seq).status().code(), absl::StatusCode::kInvalidArgument);
  auto stats = store->GetMapStats("lab");
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->scans, 0u);
  EXPECT_EQ(stats->sessions, 0u);
  EXPECT_EQ(stats->robots, 0u);
  EXPECT_EQ(store->GetSession("lab", "s1").status().code(), absl::StatusCode::kNotFound);
}

TEST_P(MapStoreContractTest, DataSurvivesReopen) {
  const ScanRecord scan = MakeScan("lab", "r1", "s1", 3, 5000);
  int64_t id = 0;
  {
    auto store = OpenWithMap();
    ASSERT_NE(store, nullptr);
    auto result = store->InsertScan(scan);
    ASSERT_TRUE(result.ok());
    id = result->scan_id;
  }
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  auto version = store->SchemaVersion();
  ASSERT_TRUE(version.ok());
  EXPECT_EQ(*version, harness().schema_version());
  auto scans = store->ListScans("lab", "s1", true);
  ASSERT_TRUE(scans.ok());
  ASSERT_EQ(scans->size(), 1u);
  EXPECT_EQ((*scans)[0].id, id);
  ExpectSameScan((*scans)[0], scan, true);
  auto again = store->InsertScan(scan);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->duplicate);
  EXPECT_EQ(again->scan_id, id);
  EXPECT_EQ(store->InsertScan(MakeScan("lab", "r1", "s1", 2)).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST_P(MapStoreContractTest, StatsAreExact) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->CreateMap("other", "").ok());
  // robot b: session "s-b" seq 4, 10; robot a: sessions "s-a2" (seq 1) and "s-a1" (seq 2, 3).
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "b", "s-b", 4, 100, 10)).ok());
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "a", "s-a2", 1, 200, 20)).ok());
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "a", "s-a1", 2, 300, 30)).ok());
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "a", "s-a1", 3, 400, 40)).ok());
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "b", "s-b", 10, 500, 50)).ok());
  ASSERT_TRUE(store->InsertScan(MakeScan("lab", "b", "s-b", 10, 999, 99)).ok());  // duplicate
  ASSERT_TRUE(store->InsertScan(MakeScan("other", "c", "s-c", 1, 7000, 700)).ok());

  auto stats = store->GetMapStats("lab");
  ASSERT_TRUE(stats.ok()) << stats.status();
  EXPECT_EQ(stats->map.name, "lab");
  EXPECT_EQ(stats->map.description, "the lab");
  EXPECT_EQ(stats->scans, 5u);
  EXPECT_EQ(stats->robots, 2u);
  EXPECT_EQ(stats->sessions, 3u);
  EXPECT_EQ(stats->payload_bytes, 1500u);
  EXPECT_EQ(stats->points, 150u);
  EXPECT_THAT(stats->robot_names, ElementsAre("a", "b"));
  ASSERT_EQ(stats->session_list.size(), 3u);
  const SessionRecord& a1 = stats->session_list[0];
  EXPECT_EQ(a1.session_name, "s-a1");
  EXPECT_EQ(a1.robot_name, "a");
  EXPECT_EQ(a1.scan_count, 2u);
  EXPECT_EQ(a1.last_seq, 3u);
  EXPECT_EQ(a1.first_stamp_ns, MakeScan("", "", "", 2).stamp_ns);
  EXPECT_EQ(a1.last_stamp_ns, MakeScan("", "", "", 3).stamp_ns);
  EXPECT_EQ(stats->session_list[1].session_name, "s-a2");
  EXPECT_EQ(stats->session_list[1].scan_count, 1u);
  const SessionRecord& b = stats->session_list[2];
  EXPECT_EQ(b.session_name, "s-b");
  EXPECT_EQ(b.robot_name, "b");
  EXPECT_EQ(b.scan_count, 2u);
  EXPECT_EQ(b.last_seq, 10u);

  auto session = store->GetSession("lab", "s-b");
  ASSERT_TRUE(session.ok());
  EXPECT_EQ(session->robot_name, "b");
  EXPECT_EQ(session->scan_count, 2u);
  EXPECT_EQ(session->last_seq, 10u);
  EXPECT_EQ(session->first_stamp_ns, MakeScan("", "", "", 4).stamp_ns);
  EXPECT_EQ(session->last_stamp_ns, MakeScan("", "", "", 10).stamp_ns);
  EXPECT_EQ(store->GetSession("other", "s-b").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->GetSession("nope", "s-b").status().code(), absl::StatusCode::kNotFound);

  auto other = store->GetMapStats("other");
  ASSERT_TRUE(other.ok());
  EXPECT_EQ(other->scans, 1u);
  EXPECT_EQ(other->payload_bytes, 7000u);
  EXPECT_EQ(other->points, 700u);
  EXPECT_THAT(other->robot_names, ElementsAre("c"));
}

TEST_P(MapStoreContractTest, IntegrityCheckIsOk) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  for (uint64_t seq = 1; seq <= 20; ++seq) {
    ASSERT_TRUE(store->InsertScan(MakeScan("lab", "r1", "s1", seq, 20'000)).ok());
  }
  auto check = store->IntegrityCheck();
  ASSERT_TRUE(check.ok()) << check.status();
  EXPECT_EQ(*check, "ok");
}

TEST_P(MapStoreContractTest, ReadOnlyStoreRefusesWrites) {
  {
    auto store = OpenWithMap();
    ASSERT_NE(store, nullptr);
  }
  auto reader = OpenStore(/*read_only=*/true);
  ASSERT_NE(reader, nullptr);
  EXPECT_EQ(reader->CreateMap("x", "").status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(reader->InsertScan(MakeScan("lab", "r1", "s1", 1)).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(ScanCount(reader.get()), 0u);
}

INSTANTIATE_STORE_CONTRACT(MapStoreContractTest);

}  // namespace
}  // namespace hybridmap::storage
