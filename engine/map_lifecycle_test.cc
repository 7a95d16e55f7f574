#include "engine/map_lifecycle.h"

#include <atomic>
#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"

namespace hybridmap::engine {
namespace {

// A deletion refuses while a stream has the map open unless forced; while it runs, new streams
// and writes of the map are ABORTED and it waits for the write under way; afterwards the stream
// that had the map open finds it deleted (NOT_FOUND), a new stream does not, and the listeners
// heard of it once.
TEST(MapLifecycleTest, ADeletionWaitsForWritesAndTheStreamsThatHadTheMapFindItDeleted) {
  MapLifecycle maps;
  std::vector<std::string> told;
  maps.OnDeleted([&](const std::string& map) { told.push_back(map); });
  absl::StatusOr<uint64_t> stream = maps.Open("lab");
  ASSERT_TRUE(stream.ok());
  maps.OpenSession("lab", "r1.a");
  EXPECT_EQ(maps.open_streams("lab"), 1u);
  EXPECT_EQ(maps.OpenSessions("lab"), (std::set<std::string>{"r1.a"}));
  const absl::Status refused = maps.BeginDelete("lab", /*force=*/false);
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition) << refused;
  EXPECT_NE(refused.message().find("1 open ingest stream"), absl::string_view::npos);

  ASSERT_TRUE(maps.BeginWrite("lab", *stream).ok());  // a scan being stored
  ASSERT_TRUE(maps.BeginDelete("lab", /*force=*/true).ok());
  EXPECT_EQ(maps.BeginDelete("lab", true).code(), absl::StatusCode::kAborted);
  EXPECT_EQ(maps.Open("lab").status().code(), absl::StatusCode::kAborted);
  EXPECT_EQ(maps.BeginWrite("lab", *stream).code(), absl::StatusCode::kAborted);
  EXPECT_TRUE(maps.Open("depot").ok()) << "another map goes on";
  std::atomic<bool> waited{false};
  std::thread deletion([&] {
    maps.AwaitNoWrites("lab");
    waited = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_FALSE(waited.load()) << "the deletion did not wait for the write under way";
  maps.EndWrite("lab");
  deletion.join();
  EXPECT_TRUE(told.empty());
  maps.EndDelete("lab", /*deleted=*/true);
  EXPECT_EQ(told, std::vector<std::string>{"lab"});

  EXPECT_EQ(maps.BeginWrite("lab", *stream).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(maps.CheckNotDeleted("lab", *stream).code(), absl::StatusCode::kNotFound);
  absl::StatusOr<uint64_t> fresh = maps.Open("lab");
  ASSERT_TRUE(fresh.ok());
  EXPECT_TRUE(maps.BeginWrite("lab", *fresh).ok());
  maps.EndWrite("lab");
  maps.Close("lab");
  maps.CloseSession("lab", "r1.a");
  maps.Close("lab");
  EXPECT_EQ(maps.open_streams("lab"), 0u);
  EXPECT_TRUE(maps.OpenSessions("lab").empty());
}

// A deletion the store refused changes nothing for the streams: they go on writing.
TEST(MapLifecycleTest, AFailedDeletionLeavesTheStreamsWriting) {
  MapLifecycle maps;
  int told = 0;
  maps.OnDeleted([&](const std::string&) { ++told; });
  absl::StatusOr<uint64_t> stream = maps.Open("lab");
  ASSERT_TRUE(stream.ok());
  ASSERT_TRUE(maps.BeginDelete("lab", true).ok());
  maps.AwaitNoWrites("lab");
  maps.EndDelete("lab", /*deleted=*/false);
  EXPECT_EQ(told, 0);
  EXPECT_TRUE(maps.BeginWrite("lab", *stream).ok());
  maps.EndWrite("lab");
  EXPECT_TRUE(maps.CheckNotDeleted("lab", *stream).ok());
}

}  // namespace
}  // namespace hybridmap::engine
