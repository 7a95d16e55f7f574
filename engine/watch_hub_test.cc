#include "engine/watch_hub.h"

#include <atomic>
#include <chrono>
#include <thread>

#include "gtest/gtest.h"

namespace hybridmap::engine {
namespace {

using std::chrono::milliseconds;

TEST(WatchHubTest, PollerWakesWaitersAndLimitIsEnforced) {
  std::atomic<core::Version> latest{3};
  WatchHub hub([&](const std::string&) -> absl::StatusOr<core::Version> { return latest.load(); },
               /*max_watchers=*/2, milliseconds(5));
  auto a = hub.Subscribe("m");
  ASSERT_TRUE(a.ok());
  auto b = hub.Subscribe("m");
  ASSERT_TRUE(b.ok());
  auto c = hub.Subscribe("other");
  EXPECT_EQ(c.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(hub.watchers(), 2u);
  EXPECT_EQ(a->WaitAbove(2, milliseconds(5000)), 3);
  // Nothing new: times out with the same version.
  EXPECT_EQ(a->WaitAbove(3, milliseconds(50)), 3);
  std::thread commit([&] {
    std::this_thread::sleep_for(milliseconds(30));
    latest = 7;
  });
  EXPECT_EQ(b->WaitAbove(3, milliseconds(5000)), 7);
  commit.join();
  // Notify wakes without waiting for the poller.
  hub.Notify("m", 9);
  EXPECT_EQ(a->WaitAbove(7, milliseconds(1)), 9);
}

// A deleted map (Forget) wakes its watchers with kMapDeleted at once, and only those subscribed
// before: a watcher of the map made again under the name waits for its versions as usual.
TEST(WatchHubTest, ForgetWakesTheMapsWatchersWithMapDeleted) {
  std::atomic<core::Version> latest{3};
  WatchHub hub([&](const std::string&) -> absl::StatusOr<core::Version> { return latest.load(); },
               /*max_watchers=*/4, milliseconds(5));
  auto old = hub.Subscribe("m");
  auto other = hub.Subscribe("n");
  ASSERT_TRUE(old.ok() && other.ok());
  ASSERT_EQ(old->WaitAbove(2, milliseconds(5000)), 3);
  std::thread forget([&] {
    std::this_thread::sleep_for(milliseconds(30));
    latest = 0;  // the map made again: nothing committed yet
    hub.Forget("m");
  });
  const auto start = std::chrono::steady_clock::now();
  EXPECT_EQ(old->WaitAbove(3, milliseconds(5000)), WatchHub::kMapDeleted);
  EXPECT_LT(std::chrono::steady_clock::now() - start, milliseconds(4000));
  forget.join();
  EXPECT_EQ(old->WaitAbove(3, milliseconds(1)), WatchHub::kMapDeleted);  // for good
  EXPECT_EQ(other->WaitAbove(2, milliseconds(5000)), 3) << "another map is not touched";
  auto again = hub.Subscribe("m");
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->WaitAbove(0, milliseconds(50)), 0);
  latest = 1;
  EXPECT_EQ(again->WaitAbove(0, milliseconds(5000)), 1);
}

TEST(WatchHubTest, UnsubscribeFreesASlot) {
  WatchHub hub([](const std::string&) -> absl::StatusOr<core::Version> { return 0; }, 1,
               milliseconds(5));
  {
    auto a = hub.Subscribe("m");
    ASSERT_TRUE(a.ok());
    EXPECT_FALSE(hub.Subscribe("m").ok());
  }
  EXPECT_EQ(hub.watchers(), 0u);
  EXPECT_TRUE(hub.Subscribe("m").ok());
}

}  // namespace
}  // namespace hybridmap::engine
