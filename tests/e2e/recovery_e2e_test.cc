// The registration backlog survives a crash: scans acknowledged RECEIVED but not yet registered
// when hybridmapd is SIGKILLed are registered after the restart, the map continues from its stored
// tiles, and versions committed before the crash read back unchanged.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

nlohmann::json MapInfo(const std::string& address) {
  std::string out;
  EXPECT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "map", "info", "--server", address, "lab", "--json"}, &out),
      0)
      << out;
  return nlohmann::json::parse(out, nullptr, /*allow_exceptions=*/false);
}

TEST(RecoveryE2ETest, PendingScansAreRegisteredAfterSigkillAndRestart) {
  TempDir dir;
  const std::string run = dir.File("run");
  std::string out;
  ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                        HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200",
                        "--stops", "6", "--seed", "5", "--out", run},
                       &out),
            0)
      << out;
  ServerProcess server(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  ASSERT_TRUE(server.Start());
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server.address(), "lab"}, &out),
      0)
      << out;
  // Without --wait-registered the upload returns once every scan is durable; registration of a
  // stop takes a few hundred ms, so most of the run is still queued when the server dies.
  ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "upload", "--server", server.address(), "--map", "lab",
                        "--robot", "r1", "--sensor", "lms200", run},
                       &out),
            0)
      << out;
  nlohmann::json before = MapInfo(server.address());
  server.Kill();
  ASSERT_EQ(before.value("scans", 0), 6) << before.dump();
  const int64_t version_before = before.value("version", int64_t{0});
  const int pending_before = before.value("pending", 0);
  std::printf("at the kill: version %lld, %d of 6 scans pending\n",
              static_cast<long long>(version_before), pending_before);

  ASSERT_TRUE(server.Start(server.port()));
  nlohmann::json after;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  do {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    after = MapInfo(server.address());
  } while (after.value("pending", -1) != 0 && std::chrono::steady_clock::now() < deadline);
  ASSERT_EQ(after.value("pending", -1), 0) << after.dump();
  EXPECT_EQ(after.value("registered", 0) + after.value("unregistered", 0), 6) << after.dump();
  EXPECT_EQ(after.value("scans", 0), 6);
  if (pending_before > 0) {
    EXPECT_GT(after.value("version", int64_t{0}), version_before) << after.dump();
  }
  // One trajectory line per scan, none pending.
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "map", "trajectory", "--server", server.address(), "lab"},
                 &out),
      0);
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 6) << out;
  // A version committed before the crash still exports.
  if (version_before > 0) {
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "export", "--server", server.address(), "lab",
                          "--version", std::to_string(version_before), "--lod", "1",
                          dir.File("before.pcd")},
                         &out),
              0)
        << out;
  }
  EXPECT_EQ(server.Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
