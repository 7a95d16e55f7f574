// Admin.Backup through the real hybridmapd (issue 19): a backup taken while a robot uploads is a
// database that passes integrity_check and, served by a second hybridmapd, answers GetTiles at
// the backup's version byte for byte as the original does at that version.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <random>
#include <string>
#include <thread>

#include "client/access_client.h"
#include "client/client.h"
#include "client/scan_uploader.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::ServerProcess;
using testing::TempDir;

constexpr int kScans = 40;

// A robot driving along a wall-lined corridor, a scan every 20 cm.
class Corridor : public client::ScanSource {
 public:
  size_t size() const override { return kScans; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    // At a robot's pace, so that the backup falls in the middle of the run.
    if (index > 0) std::this_thread::sleep_for(std::chrono::milliseconds(250));
    std::mt19937 rng(static_cast<uint32_t>(index));
    std::uniform_real_distribution<float> along(-4.0f, 4.0f), up(0.0f, 2.5f);
    client::Scan scan;
    scan.stamp_ns = 1'000'000'000LL * static_cast<int64_t>(index + 1);
    scan.odom_pose.translation = {0.2 * static_cast<double>(index), 0.0, 0.0};
    for (int i = 0; i < 8000; ++i) {
      scan.cloud.points.emplace_back(along(rng), (i % 2 == 0) ? 1.5f : -1.5f, up(rng));
      scan.cloud.points.emplace_back(along(rng), along(rng) * 0.35f, 0.0f);
    }
    return scan;
  }
};

// PRAGMA integrity_check of `db` by the sqlite3 command (a reader of its own).
std::string IntegrityCheck(const std::string& db) {
  std::string output;
  if (testing::RunCommand({"/usr/bin/sqlite3", "-readonly", db, "PRAGMA integrity_check;"},
                          &output) != 0) {
    return "sqlite3 failed: " + output;
  }
  return output.substr(0, output.find('\n'));
}

// Every LOD 0 points tile of `map` at `version`, with its parts, in key order.
std::vector<client::Tile> TilesAt(client::Client& c, const std::string& map, int64_t version) {
  client::TileQuery query;
  query.map_id = map;
  query.version = version;
  auto list = c.ListTiles(query);
  EXPECT_TRUE(list.ok()) << list.status();
  if (!list.ok()) return {};
  std::vector<core::TileKey> keys;
  for (const client::TileInfo& t : list->tiles) keys.push_back(t.key);
  auto tiles = c.GetTiles(map, keys, version);
  EXPECT_TRUE(tiles.ok()) << tiles.status();
  return tiles.ok() ? *tiles : std::vector<client::Tile>{};
}

TEST(BackupE2ETest, ABackupDuringAnUploadRestoresToTheSameTilesAtItsVersion) {
  TempDir dir;
  ServerProcess server(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off", "--backup-dir", dir.File("backups")}));
  client::Client admin(client::CreateChannel(server.address()));
  ASSERT_TRUE(admin.CreateMap("lab", "").ok());

  client::UploadOptions options;
  options.wait_for_registration = false;
  client::Client robot(client::CreateChannel(server.address()));
  std::atomic<size_t> acked{0};
  options.on_progress = [&](const client::UploadProgress& p) { acked = p.acked; };
  client::ScanUploader uploader(robot, {"lab", "r1", "r1.corridor"}, options);
  Corridor source;
  client::UploadResult result;
  std::thread upload([&] { result = uploader.Run(source); });
  // Back up once some versions are committed and the upload is still going.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  int64_t version_before = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    auto info = admin.GetMapInfo("lab");
    if (info.ok()) version_before = info->version;
    if (version_before >= 2) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(version_before, 2);
  client::AccessClient access(client::CreateChannel(server.address()));
  const size_t acked_at_backup = acked.load();
  auto backup = access.Backup("during-upload.sqlite");
  upload.join();
  ASSERT_TRUE(backup.ok()) << backup.status();
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_LT(acked_at_backup, static_cast<size_t>(kScans)) << "the upload ended before the backup";
  EXPECT_EQ(backup->path, dir.File("backups") + "/during-upload.sqlite");
  EXPECT_GT(backup->bytes, 0u);
  EXPECT_EQ(access.Backup("during-upload.sqlite").status().code(),
            absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(access.Backup("../escape").status().code(), absl::StatusCode::kInvalidArgument);

  EXPECT_EQ(IntegrityCheck(backup->path), "ok");
  // Restore: serve the copy (docs/security.md, "Backup and restore").
  ServerProcess restored(HYBRIDMAPD_PATH, backup->path, dir.path());
  ASSERT_TRUE(restored.Start(0, {"--hybrid-pass", "off"}));
  client::Client from_backup(client::CreateChannel(restored.address()));
  auto info = from_backup.GetMapInfo("lab");
  ASSERT_TRUE(info.ok()) << info.status();
  const int64_t at = info->version;
  EXPECT_GE(at, version_before);
  auto now = admin.GetMapInfo("lab");
  ASSERT_TRUE(now.ok());
  EXPECT_GT(now->scans, info->scans) << "the upload went on after the backup";

  const std::vector<client::Tile> original = TilesAt(admin, "lab", at);
  const std::vector<client::Tile> copy = TilesAt(from_backup, "lab", at);
  ASSERT_FALSE(original.empty());
  ASSERT_EQ(copy.size(), original.size());
  for (size_t i = 0; i < original.size(); ++i) {
    EXPECT_EQ(copy[i].key, original[i].key);
    EXPECT_EQ(copy[i].content_hash, original[i].content_hash);
    ASSERT_EQ(copy[i].parts.size(), original[i].parts.size());
    for (size_t p = 0; p < original[i].parts.size(); ++p) {
      EXPECT_EQ(copy[i].parts[p].data, original[i].parts[p].data) << "tile " << i << " part " << p;
    }
  }
  EXPECT_EQ(restored.Terminate(), 0);
  EXPECT_EQ(server.Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
