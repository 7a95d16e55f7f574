// End to end: the real hybridmapd process on 127.0.0.1, a real SQLite file, the real client
// library and CLI, real Draco payloads.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <thread>

#include "client/client.h"
#include "client/scan_uploader.h"
#include "io/scan_io.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::ServerProcess;
using testing::TempDir;

constexpr int kScans = 50;

core::PointCloud MakeCloud(int index) {
  std::mt19937 rng(static_cast<uint32_t>(index));
  std::uniform_real_distribution<float> d(-6.0f, 6.0f);
  core::PointCloud cloud;
  for (int i = 0; i < 20000; ++i) cloud.points.emplace_back(d(rng), d(rng), d(rng) * 0.25f + 1.5f);
  return cloud;
}

core::Pose MakeOdom(int index) {
  core::Pose p;
  p.translation = {0.5 * index, 0.1 * index, 0.0};
  p.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.02 * index, Eigen::Vector3d::UnitZ()));
  return p;
}

class SyntheticSource : public client::ScanSource {
 public:
  size_t size() const override { return kScans; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    client::Scan scan;
    scan.stamp_ns = 1'700'000'000'000'000'000 + static_cast<int64_t>(index) * 100'000'000;
    scan.odom_pose = MakeOdom(static_cast<int>(index));
    scan.extrinsic.translation = {-0.77, 0.0, 1.4};
    scan.cloud = MakeCloud(static_cast<int>(index));
    scan.name = "synthetic " + std::to_string(index);
    return scan;
  }
};

// seq → number of rows, read straight from the SQLite file (read-only, beside the server).
std::map<int64_t, int> StoredSeqs(const std::string& db, const std::string& session) {
  std::map<int64_t, int> out;
  sqlite3* con = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db.c_str(), &con, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(con,
                               "SELECT s.seq, COUNT(*) FROM scans s JOIN sessions e ON "
                               "s.session_id = e.id WHERE e.name = ? GROUP BY s.seq",
                               -1, &st, nullptr),
            SQLITE_OK)
      << sqlite3_errmsg(con);
  sqlite3_bind_text(st, 1, session.c_str(), -1, SQLITE_TRANSIENT);
  while (sqlite3_step(st) == SQLITE_ROW) {
    out[sqlite3_column_int64(st, 0)] = sqlite3_column_int(st, 1);
  }
  sqlite3_finalize(st);
  sqlite3_close(con);
  return out;
}

std::string IntegrityCheck(const std::string& db) {
  sqlite3* con = nullptr;
  sqlite3_open_v2(db.c_str(), &con, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(con, "PRAGMA integrity_check", -1, &st, nullptr);
  std::string result = "no answer";
  if (sqlite3_step(st) == SQLITE_ROW) {
    result = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
  }
  sqlite3_finalize(st);
  sqlite3_close(con);
  return result;
}

TEST(IngestE2ETest, SigkillMidUploadThenResumeStoresEveryAckedScanExactlyOnce) {
  TempDir dir;
  const std::string db = dir.File("map.sqlite");
  ServerProcess server(HYBRIDMAPD_PATH, db, dir.path());
  ASSERT_TRUE(server.Start());
  const int port = server.port();

  client::Client admin(client::CreateChannel(server.address()));
  ASSERT_TRUE(admin.CreateMap("lab", "e2e").ok());

  // Upload on a thread; record every seq acknowledged.
  client::Client uploader_client(client::CreateChannel(server.address()));
  client::UploadOptions options;
  options.backoff.initial_backoff = std::chrono::milliseconds(50);
  options.backoff.max_backoff = std::chrono::milliseconds(500);
  std::atomic<size_t> acked{0};
  options.on_progress = [&](const client::UploadProgress& p) { acked = p.acked; };
  client::ScanUploader uploader(uploader_client, {"lab", "robot-1", "robot-1.e2e"}, options);
  SyntheticSource source;
  client::UploadResult result;
  std::thread upload([&] { result = uploader.Run(source); });

  // Kill the server in the middle of the run, then bring it back on the same port.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (acked.load() < kScans / 2 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const size_t acked_before_kill = acked.load();
  server.Kill();
  ASSERT_GT(acked_before_kill, 0u);
  ASSERT_LT(acked_before_kill, static_cast<size_t>(kScans)) << "upload finished before the kill";
  // Every scan acknowledged so far is durable in the file the killed server left behind.
  const std::map<int64_t, int> after_kill = StoredSeqs(db, "robot-1.e2e");
  for (size_t seq = 1; seq <= acked_before_kill; ++seq) {
    ASSERT_EQ(after_kill.count(static_cast<int64_t>(seq)), 1u) << "acked seq " << seq << " lost";
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(server.Start(port));
  upload.join();

  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_TRUE(result.summary.complete());
  EXPECT_GE(result.summary.retries, 1u);
  const std::map<int64_t, int> stored = StoredSeqs(db, "robot-1.e2e");
  ASSERT_EQ(stored.size(), static_cast<size_t>(kScans));
  for (int seq = 1; seq <= kScans; ++seq) {
    ASSERT_EQ(stored.count(seq), 1u) << "seq " << seq << " missing";
    EXPECT_EQ(stored.at(seq), 1) << "seq " << seq << " stored more than once";
  }
  auto info = admin.GetMapInfo("lab");
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->scans, static_cast<uint64_t>(kScans));
  EXPECT_EQ(info->points, static_cast<uint64_t>(kScans) * 20000);
  EXPECT_EQ(server.Terminate(), 0);
  EXPECT_EQ(IntegrityCheck(db), "ok");
}

TEST(IngestE2ETest, SigtermDrainsAndRestartKeepsEverything) {
  TempDir dir;
  const std::string db = dir.File("map.sqlite");
  ServerProcess server(HYBRIDMAPD_PATH, db, dir.path());
  ASSERT_TRUE(server.Start());
  client::Client c(client::CreateChannel(server.address()));
  ASSERT_TRUE(c.CreateMap("m", "").ok());
  EXPECT_EQ(server.Terminate(), 0);
  ASSERT_TRUE(server.Start());
  client::Client c2(client::CreateChannel(server.address()));
  auto maps = c2.ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 1u);
  EXPECT_EQ((*maps)[0].map_id, "m");
  EXPECT_EQ(server.Terminate(), 0);
}

TEST(IngestE2ETest, CliUploadOfARecordedRunResumesAfterSigkill) {
  TempDir dir;
  const std::string run = dir.File("run");
  std::filesystem::create_directories(run);
  std::vector<io::StampedPose> poses;
  for (int i = 0; i < kScans; ++i) {
    char name[64];
    std::snprintf(name, sizeof(name), "/scan_%04d.pcd", i);
    ASSERT_TRUE(io::WriteScanFile(run + name, MakeCloud(i)).ok());
    poses.push_back({1'000'000'000LL * i, MakeOdom(i)});
  }
  ASSERT_TRUE(io::WriteTumFile(run + "/poses.txt", poses).ok());
  core::Pose extrinsic;
  extrinsic.translation = {-0.77, 0.0, 1.4};
  ASSERT_TRUE(io::WriteExtrinsicFile(run + "/extrinsic.txt", extrinsic).ok());

  const std::string db = dir.File("map.sqlite");
  ServerProcess server(HYBRIDMAPD_PATH, db, dir.path());
  ASSERT_TRUE(server.Start());
  std::string out;
  ASSERT_EQ(testing::RunCommand(
                {HYBRIDMAP_CLI_PATH, "map", "create", "--server", server.address(), "lab"}, &out),
            0)
      << out;
  const std::vector<std::string> upload = {
      HYBRIDMAP_CLI_PATH, "upload", "--server", server.address(), "--map", "lab",
      "--robot",          "r2",     "--sensor", "sr4000",         run};
  // First run: kill the server part-way, the CLI gives up or keeps retrying; either way a second
  // run against the restarted server must complete without storing anything twice.
  std::thread killer([&] {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (StoredSeqs(db, "r2.run").size() < kScans / 3 &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    server.Kill();
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    server.Start(server.port());
  });
  const int first = testing::RunCommand(upload, &out);
  killer.join();
  ASSERT_TRUE(server.running());
  if (first != 0) {
    ASSERT_EQ(testing::RunCommand(upload, &out), 0) << out;
  }
  const std::map<int64_t, int> stored = StoredSeqs(db, "r2.run");
  ASSERT_EQ(stored.size(), static_cast<size_t>(kScans)) << out;
  for (const auto& [seq, count] : stored) EXPECT_EQ(count, 1) << "seq " << seq;
  // A third run sends nothing: everything is already stored.
  ASSERT_EQ(testing::RunCommand(upload, &out), 0) << out;
  EXPECT_EQ(StoredSeqs(db, "r2.run").size(), static_cast<size_t>(kScans));
  ASSERT_EQ(
      testing::RunCommand(
          {HYBRIDMAP_CLI_PATH, "map", "info", "--server", server.address(), "lab", "--json"}, &out),
      0);
  EXPECT_NE(out.find("\"scans\": 50"), std::string::npos) << out;
  EXPECT_EQ(server.Terminate(), 0);
  EXPECT_EQ(IntegrityCheck(db), "ok");
}

}  // namespace
}  // namespace hybridmap
