// A fleet on one map, end to end through the real hybridmapd: a RegionReplica of a map follows
// another robot's uploads (another process, `hybridmap upload`) and converges to exactly the tiles
// QueryRegion / ListTiles give at the latest version (keys and content hashes); the time from each
// version's commit to the replica's update is measured and printed. The replica's directory
// resumes (nothing fetched again); `hybridmap watch --replica DIR` as a process keeps DIR current
// and stops cleanly on SIGINT.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "client/client.h"
#include "client/region_replica.h"
#include "core/stats.h"
#include "tests/testing/server_process.h"

extern char** environ;

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

// Generous: the target is 1 s; this only catches a replica that does not follow at all.
constexpr std::chrono::seconds kMaxCommitToReplica{5};
constexpr std::chrono::seconds kConvergeTimeout{30};

using HashByKey = std::map<core::TileKey, uint64_t>;

HashByKey HashesOf(const client::ReplicaTiles& tiles) {
  HashByKey out;
  for (const auto& [key, tile] : tiles) out[key] = tile->content_hash;
  return out;
}

HashByKey HashesOf(const client::ReplicaManifest& manifest) {
  HashByKey out;
  for (const client::ReplicaTile& tile : manifest.tiles) out[tile.key] = tile.content_hash;
  return out;
}

// The points tiles of LOD 0 at `version` (0: latest; the answer's version in `resolved`).
HashByKey ServerTiles(client::Client& client, int64_t version, int64_t* resolved = nullptr) {
  client::TileQuery query;
  query.map_id = "lab";
  query.version = version;
  absl::StatusOr<client::TileList> list = client.ListTiles(query);
  EXPECT_TRUE(list.ok()) << list.status();
  HashByKey out;
  if (!list.ok()) return out;
  for (const client::TileInfo& tile : list->tiles) out[tile.key] = tile.content_hash;
  if (resolved != nullptr) *resolved = list->version;
  return out;
}

using core::Median;

class ReplicaE2ETest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    std::string out;
    for (int route = 0; route < 2; ++route) {
      ASSERT_EQ(
          RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                      HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200", "--robot",
                      std::to_string(route), "--stops", "9", "--seed", "5", "--out", Run(route)},
                     &out),
          0)
          << out;
    }
    server_ = new ServerProcess(HYBRIDMAPD_PATH, dir_->File("map.sqlite"), dir_->path());
    ASSERT_TRUE(server_->Start());
    ASSERT_EQ(
        RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server_->address(), "lab"},
                   &out),
        0)
        << out;
  }
  static void TearDownTestSuite() {
    delete server_;
    delete dir_;
  }
  static std::string Run(int route) { return dir_->File("run" + std::to_string(route)); }

  // Another robot: `hybridmap upload` of run `route` as robot r<route>, as its own process.
  static void Upload(int route) {
    std::string out;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "upload", "--server", server_->address(), "--map",
                          "lab", "--robot", "r" + std::to_string(route), "--sensor", "lms200",
                          "--wait-registered", Run(route)},
                         &out),
              0)
        << out;
  }

  static TempDir* dir_;
  static ServerProcess* server_;
};

TempDir* ReplicaE2ETest::dir_ = nullptr;
ServerProcess* ReplicaE2ETest::server_ = nullptr;

// Until the replica holds exactly the server's latest tiles (true) or the timeout passes.
bool Converge(client::RegionReplica& replica, client::Client& client) {
  const auto deadline = std::chrono::steady_clock::now() + kConvergeTimeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (HashesOf(*replica.snapshot().tiles) == ServerTiles(client, 0)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return false;
}

TEST_F(ReplicaE2ETest, FollowsAnotherRobotAndResumesFromItsDirectory) {
  client::Client client(client::CreateChannel(server_->address()));
  client::RegionReplicaOptions options;
  options.map_id = "lab";
  options.directory = dir_->File("replica");
  std::mutex mu;
  std::vector<double> latencies_ms;  // commit → replica, per update
  std::vector<double> event_ms;      // commit → the event's arrival
  {
    client::RegionReplica replica(client, options);
    replica.set_on_update([&](const client::ReplicaUpdate& u) {
      if (u.initial || u.commit_ns <= 0) return;
      const auto applied_ns =
          std::chrono::duration_cast<std::chrono::nanoseconds>(u.applied.time_since_epoch());
      const auto received_ns =
          std::chrono::duration_cast<std::chrono::nanoseconds>(u.event_received.time_since_epoch());
      std::lock_guard<std::mutex> lock(mu);
      latencies_ms.push_back(static_cast<double>(applied_ns.count() - u.commit_ns) / 1e6);
      event_ms.push_back(static_cast<double>(received_ns.count() - u.commit_ns) / 1e6);
    });
    ASSERT_TRUE(replica.Start().ok());
    ASSERT_TRUE(replica.WaitForVersion(0, std::chrono::seconds(10))) << replica.last_error();
    Upload(0);
    ASSERT_TRUE(Converge(replica, client));
    const client::ReplicaSnapshot snapshot = replica.snapshot();
    EXPECT_GT(snapshot.tiles->size(), 4u);
    // The snapshot is exactly the map at the version it names.
    EXPECT_EQ(HashesOf(*snapshot.tiles), ServerTiles(client, snapshot.version));
    replica.Stop();
    EXPECT_TRUE(replica.final_status().ok()) << replica.final_status();
    absl::StatusOr<client::ReplicaManifest> manifest =
        client::ReadReplicaManifest(options.directory);
    ASSERT_TRUE(manifest.ok()) << manifest.status();
    EXPECT_EQ(manifest->version, snapshot.version);
    EXPECT_EQ(HashesOf(*manifest), HashesOf(*snapshot.tiles));
    EXPECT_EQ(client::LoadReplicaTiles(options.directory, *manifest).size(),
              snapshot.tiles->size());
    // The tiles' points decode.
    absl::StatusOr<core::PointCloud> points =
        client::DecodeTilePoints(*snapshot.tiles->begin()->second);
    ASSERT_TRUE(points.ok()) << points.status();
    EXPECT_GT(points->size(), 0u);
  }
  {
    std::lock_guard<std::mutex> lock(mu);
    ASSERT_FALSE(latencies_ms.empty());
    const double worst = *std::max_element(latencies_ms.begin(), latencies_ms.end());
    std::printf(
        "replica: %zu updates, commit -> replica median %.1f ms, max %.1f ms (commit -> event "
        "median %.1f ms)\n",
        latencies_ms.size(), Median(latencies_ms), worst, Median(event_ms));
    const double bound_ms = std::chrono::duration<double, std::milli>(kMaxCommitToReplica).count();
    EXPECT_LE(worst, bound_ms);
  }
  // Resumed from the directory: every tile known, nothing fetched again.
  client::RegionReplica resumed(client, options);
  client::ReplicaUpdate first;
  resumed.set_on_update([&](const client::ReplicaUpdate& u) {
    if (u.initial) first = u;
  });
  const int64_t before = resumed.version();
  ASSERT_TRUE(resumed.Start().ok());
  EXPECT_GT(resumed.version(), before);  // the manifest's version, before the server answers
  ASSERT_TRUE(resumed.WaitForVersion(1, std::chrono::seconds(10))) << resumed.last_error();
  resumed.Stop();
  EXPECT_TRUE(first.initial);
  EXPECT_TRUE(first.added.empty());
  EXPECT_TRUE(first.changed.empty());
  EXPECT_EQ(first.unchanged, resumed.snapshot().tiles->size());
}

// The server goes away (SIGTERM) and comes back on the same port: the replica reports the
// failure, retries with backoff, and follows the next upload from where it was.
TEST_F(ReplicaE2ETest, ReconnectsWhenTheServerComesBack) {
  client::Client client(client::CreateChannel(server_->address()));
  client::RegionReplicaOptions options;
  options.map_id = "lab";
  options.backoff.max_backoff = std::chrono::milliseconds(500);
  client::RegionReplica replica(client, options);
  std::mutex mu;
  std::vector<absl::Status> errors;
  replica.set_on_error([&](const absl::Status& status, std::chrono::milliseconds) {
    std::lock_guard<std::mutex> lock(mu);
    errors.push_back(status);
  });
  ASSERT_TRUE(replica.Start().ok());
  ASSERT_TRUE(replica.WaitForVersion(0, std::chrono::seconds(10))) << replica.last_error();
  Upload(0);
  ASSERT_TRUE(Converge(replica, client));
  const int64_t before = replica.version();
  const auto t0 = std::chrono::steady_clock::now();
  const auto seconds = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  ASSERT_EQ(server_->Terminate(), 0);
  std::printf("server stopped after %.2f s\n", seconds());
  std::this_thread::sleep_for(std::chrono::seconds(2));
  EXPECT_TRUE(replica.running());
  EXPECT_EQ(replica.version(), before);  // the tiles are kept meanwhile
  ASSERT_TRUE(server_->Start(server_->port()));
  std::printf("server back after %.2f s\n", seconds());
  Upload(1);
  std::printf("uploaded after %.2f s\n", seconds());
  ASSERT_TRUE(Converge(replica, client));
  std::printf("converged after %.2f s\n", seconds());
  EXPECT_GT(replica.version(), before);
  replica.Stop();
  EXPECT_TRUE(replica.final_status().ok()) << replica.final_status();
  std::lock_guard<std::mutex> lock(mu);
  ASSERT_FALSE(errors.empty());
  std::printf("replica: %zu failures while the server was away, first: %s, last: %s\n",
              errors.size(), errors.front().ToString().c_str(), errors.back().ToString().c_str());
}

// `hybridmap watch --replica DIR` as a process while another robot uploads; SIGINT stops it.
TEST_F(ReplicaE2ETest, WatchReplicaCommandKeepsItsDirectoryCurrent) {
  const std::string dir = dir_->File("cli_replica");
  const std::string out_file = dir_->File("watch.out");
  const std::vector<std::string> args = {HYBRIDMAP_CLI_PATH, "watch",     "lab", "--server",
                                         server_->address(), "--replica", dir};
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                   0644);
  pid_t pid = -1;
  ASSERT_EQ(posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&actions);
  // The first synchronisation writes the manifest; then the other robot uploads.
  const auto started = std::chrono::steady_clock::now();
  while (!client::ReadReplicaManifest(dir).ok() &&
         std::chrono::steady_clock::now() - started < std::chrono::seconds(10)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  Upload(1);
  client::Client client(client::CreateChannel(server_->address()));
  int64_t latest = 0;
  const HashByKey expected = ServerTiles(client, 0, &latest);
  bool current = false;
  client::ReplicaManifest manifest;
  const auto deadline = std::chrono::steady_clock::now() + kConvergeTimeout;
  while (!current && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    absl::StatusOr<client::ReplicaManifest> read = client::ReadReplicaManifest(dir);
    if (read.ok()) manifest = *read;
    current = read.ok() && HashesOf(*read) == expected;
  }
  kill(pid, SIGINT);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  std::string out;
  RunCommand({"/bin/cat", out_file}, &out);
  EXPECT_TRUE(current) << out;
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status << "\n" << out;
  // The manifest names a version at which the map has exactly its tiles.
  EXPECT_LE(manifest.version, latest);
  EXPECT_EQ(ServerTiles(client, manifest.version), expected);
  EXPECT_NE(out.find("ms from commit"), std::string::npos) << out;
  std::printf("%s", out.c_str());
}

}  // namespace
}  // namespace hybridmap
