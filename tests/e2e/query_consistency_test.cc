// End to end: 8 readers query the map while 3 robots upload into it (the real hybridmapd, real
// SQLite, real registration). Every answer names the version it was computed at; afterwards each
// answer is compared with a fresh read of that version: same tiles, same content hashes, same
// payload bytes (FNV-1a over the received bytes). An answer mixing two versions, or a version
// that changed after it was answered, fails the comparison.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "client/client.h"
#include "client/scan_uploader.h"
#include "core/content_hash.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::ServerProcess;
using testing::TempDir;

constexpr int kRobots = 3;
constexpr int kScansPerRobot = 8;
constexpr int kReaders = 8;
constexpr char kMap[] = "fleet";

// A 24 m x 12 m hall: floor, four walls, pillars every 4 m; points sampled with a fixed seed.
std::vector<Eigen::Vector3f> Hall() {
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::vector<Eigen::Vector3f> pts;
  for (int i = 0; i < 60000; ++i) {
    const float a = u(rng), b = u(rng);
    switch (i % 6) {
      case 0:
        pts.emplace_back(24 * a, 12 * b, 0.0f);
        break;
      case 1:
        pts.emplace_back(24 * a, 0.0f, 3 * b);
        break;
      case 2:
        pts.emplace_back(24 * a, 12.0f, 3 * b);
        break;
      case 3:
        pts.emplace_back(0.0f, 12 * a, 3 * b);
        break;
      case 4:
        pts.emplace_back(24.0f, 12 * a, 3 * b);
        break;
      default: {
        const int pillar = static_cast<int>(a * 5.999f);
        const float angle = 6.2831853f * b;
        pts.emplace_back(4.0f + 4.0f * pillar + 0.3f * std::cos(angle),
                         6.0f + 0.3f * std::sin(angle), 3 * u(rng));
      }
    }
  }
  return pts;
}

// Robot r drives along y = 3 + 3r; scans see the hall within 7 m, in the sensor frame.
class RobotSource : public client::ScanSource {
 public:
  // The first `count` scans of the robot's run.
  RobotSource(const std::vector<Eigen::Vector3f>* hall, int robot, size_t count)
      : hall_(hall), robot_(robot), count_(count) {}
  size_t size() const override { return count_; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    client::Scan scan;
    scan.stamp_ns = 1'000'000'000LL * (static_cast<int64_t>(index) + 1);
    scan.odom_pose.translation = {3.0 + 2.0 * static_cast<double>(index), 3.0 + 3.0 * robot_, 0.5};
    const Eigen::Vector3f at = scan.odom_pose.translation.cast<float>();
    std::mt19937 rng(static_cast<uint32_t>(robot_ * 1000 + index));
    std::bernoulli_distribution keep(0.5);
    for (const Eigen::Vector3f& p : *hall_) {
      if ((p - at).norm() < 7.0f && keep(rng)) scan.cloud.points.push_back(p - at);
    }
    scan.name = "robot " + std::to_string(robot_) + " scan " + std::to_string(index);
    return scan;
  }

 private:
  const std::vector<Eigen::Vector3f>* hall_;
  int robot_;
  size_t count_;
};

// What a reader was told: tiles (key → content hash and FNV of the bytes received) at a version.
struct Answer {
  std::string what;
  int64_t version = 0;
  std::map<core::TileKey, uint64_t> hashes;  // server's content hash
  std::map<core::TileKey, uint64_t> bytes;   // FNV-1a of the received bytes (0: not fetched)
};

uint64_t BytesHash(const client::Tile& tile) {
  uint64_t h = core::kFnv1a64Offset;
  for (const client::TilePartData& part : tile.parts) h = core::Fnv1a64(part.data, h);
  return h;
}

client::BoundingBox RandomBox(std::mt19937& rng) {
  std::uniform_real_distribution<double> x(-2.0, 22.0), y(-2.0, 10.0);
  client::BoundingBox box;
  box.min = {x(rng), y(rng), -1.0};
  box.max = box.min + Eigen::Vector3d(6.0, 4.0, 5.0);
  return box;
}

// One reader: alternates ListTiles + GetTiles, QueryRegion (keeping a local copy up to date) and
// GetDiff, recording every answer. Versions never go backwards for one reader.
void Read(const std::string& address, int id, const std::atomic<bool>* stop,
          std::vector<Answer>* answers, std::vector<std::string>* failures) {
  client::Client client(client::CreateChannel(address));
  std::mt19937 rng(static_cast<uint32_t>(id));
  std::map<core::TileKey, client::KnownTile> local;  // QueryRegion copy of the whole LOD 1 map
  std::map<core::TileKey, uint64_t> local_bytes;
  int64_t last_version = 0;
  int64_t diff_from = 0;
  for (int round = 0; !stop->load() || round < 3; ++round) {
    Answer answer;
    const int op = round % 3;
    if (op == 0) {
      client::TileQuery query;
      query.map_id = kMap;
      query.bbox = RandomBox(rng);
      auto list = client.ListTiles(query);
      if (!list.ok()) {
        failures->push_back("ListTiles: " + std::string(list.status().message()));
        continue;
      }
      answer.what = "ListTiles+GetTiles";
      answer.version = list->version;
      std::vector<core::TileKey> keys;
      for (const client::TileInfo& t : list->tiles) {
        answer.hashes[t.key] = t.content_hash;
        keys.push_back(t.key);
      }
      if (!keys.empty()) {
        auto tiles = client.GetTiles(kMap, keys, list->version);
        if (!tiles.ok()) {
          failures->push_back("GetTiles: " + std::string(tiles.status().message()));
          continue;
        }
        for (const client::Tile& tile : *tiles) {
          if (tile.version != list->version || tile.content_hash != answer.hashes[tile.key]) {
            failures->push_back("GetTiles answered another version than asked");
          }
          answer.bytes[tile.key] = BytesHash(tile);
        }
      }
    } else if (op == 1) {
      client::RegionQuery query;
      query.map_id = kMap;
      query.lod = 1;
      for (const auto& [key, known] : local) query.known.push_back(known);
      auto update = client.QueryRegion(query);
      if (!update.ok()) {
        failures->push_back("QueryRegion: " + std::string(update.status().message()));
        continue;
      }
      for (const core::TileKey& key : update->drop) {
        local.erase(key);
        local_bytes.erase(key);
      }
      for (const client::Tile& tile : update->tiles) {
        local[tile.key] = client::KnownTile{tile.key, tile.content_hash};
        local_bytes[tile.key] = BytesHash(tile);
      }
      answer.what = "QueryRegion (local copy)";
      answer.version = update->version;
      for (const auto& [key, known] : local) answer.hashes[key] = known.content_hash;
      answer.bytes = local_bytes;
    } else {
      client::DiffQuery query;
      query.map_id = kMap;
      query.from_version = diff_from;
      query.lods = {2};
      auto diff = client.GetDiff(query);
      if (!diff.ok()) {
        failures->push_back("GetDiff: " + std::string(diff.status().message()));
        continue;
      }
      // Recorded as "tiles of LOD 2 added or changed since from" (hash at to_version), and the
      // removed ones as hash 0; checked against two fresh listings afterwards.
      answer.what = "GetDiff from " + std::to_string(diff_from);
      answer.version = diff->to_version;
      for (const client::TileChange& c : diff->tiles) answer.hashes[c.key] = c.to_hash;
      answer.bytes[core::TileKey{}] = static_cast<uint64_t>(diff_from);  // remembers `from`
      diff_from = diff->to_version;
    }
    if (answer.version < last_version) {
      failures->push_back(answer.what + " went back from version " + std::to_string(last_version) +
                          " to " + std::to_string(answer.version));
    }
    last_version = answer.version;
    answers->push_back(std::move(answer));
  }
}

std::map<core::TileKey, client::TileInfo> ListAll(client::Client& client, int lod, int64_t version,
                                                  const std::optional<client::BoundingBox>& box) {
  client::TileQuery query;
  query.map_id = kMap;
  query.lod = lod;
  query.version = version;
  query.bbox = box;
  if (version == 0) return {};  // the empty map (a request's 0 means "latest")
  auto list = client.ListTiles(query);
  EXPECT_TRUE(list.ok()) << list.status();
  std::map<core::TileKey, client::TileInfo> out;
  if (list.ok()) {
    EXPECT_EQ(list->version, version);
    for (const client::TileInfo& t : list->tiles) out[t.key] = t;
  }
  return out;
}

TEST(QueryConsistencyE2ETest, EightReadersWhileThreeRobotsIngestSeeExactlyOneVersionEach) {
  TempDir dir;
  ServerProcess server(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  // The hybrid pass is off: its segmentation would take the CPU the readers and robots need here
  // (its commits are versions like any other; the comparison below does not depend on who wrote).
  ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off"}));
  client::Client admin(client::CreateChannel(server.address()));
  client::MapSettings settings;
  settings.tile_edge_m = 4.0;
  settings.voxel_leaf_m = 0.05;
  ASSERT_TRUE(admin.CreateMap(kMap, "consistency", settings).ok());

  const std::vector<Eigen::Vector3f> hall = Hall();
  std::atomic<bool> stop{false};
  std::vector<std::vector<Answer>> answers(kReaders);
  std::vector<std::vector<std::string>> failures(kReaders);
  std::vector<std::thread> readers;
  for (int r = 0; r < kReaders; ++r) {
    readers.emplace_back(Read, server.address(), r, &stop, &answers[r], &failures[r]);
  }
  // Each robot uploads scan after scan, waiting for each registration (the session resumes), so
  // the map gets many versions while the readers run.
  std::vector<absl::Status> uploads(kRobots);
  std::vector<size_t> processed(kRobots, 0);
  std::vector<std::thread> robots;
  for (int r = 0; r < kRobots; ++r) {
    robots.emplace_back([&, r] {
      client::Client client(client::CreateChannel(server.address()));
      client::UploadOptions options;
      options.jitter_seed = static_cast<uint64_t>(r + 1);
      const std::string robot = "robot-" + std::to_string(r);
      client::ScanUploader uploader(client, {kMap, robot, robot + ".consistency"}, options);
      for (size_t n = 1; n <= kScansPerRobot && uploads[r].ok(); ++n) {
        RobotSource source(&hall, r, n);
        const client::UploadResult result = uploader.Run(source);
        uploads[r] = result.status;
        processed[r] += result.summary.registered + result.summary.unregistered;
      }
    });
  }
  for (std::thread& t : robots) t.join();
  stop = true;
  for (std::thread& t : readers) t.join();
  for (int r = 0; r < kRobots; ++r) {
    ASSERT_TRUE(uploads[r].ok()) << uploads[r];
    EXPECT_EQ(processed[r], static_cast<size_t>(kScansPerRobot));
  }
  for (int r = 0; r < kReaders; ++r) {
    for (const std::string& f : failures[r]) ADD_FAILURE() << "reader " << r << ": " << f;
  }

  // Re-read every answered version and compare.
  client::Client check(client::CreateChannel(server.address()));
  std::set<int64_t> versions;
  size_t compared = 0;
  for (int r = 0; r < kReaders; ++r) {
    for (const Answer& a : answers[r]) {
      versions.insert(a.version);
      SCOPED_TRACE(a.what + " at version " + std::to_string(a.version));
      if (a.version == 0 && a.what.rfind("GetDiff", 0) != 0) {
        // Version 0 is the empty map (a request's 0 means "latest", so it is not re-read).
        EXPECT_TRUE(a.hashes.empty());
        ++compared;
        continue;
      }
      if (a.what == "ListTiles+GetTiles") {
        std::vector<core::TileKey> keys;
        for (const auto& [key, hash] : a.hashes) keys.push_back(key);
        if (keys.empty()) continue;
        auto tiles = check.GetTiles(kMap, keys, a.version);
        ASSERT_TRUE(tiles.ok()) << tiles.status();
        for (const client::Tile& tile : *tiles) {
          EXPECT_EQ(tile.content_hash, a.hashes.at(tile.key)) << tile.key.ToString();
          EXPECT_EQ(BytesHash(tile), a.bytes.at(tile.key)) << tile.key.ToString();
        }
      } else if (a.what.rfind("QueryRegion", 0) == 0) {
        const auto now = ListAll(check, 1, a.version, std::nullopt);
        ASSERT_EQ(now.size(), a.hashes.size());
        for (const auto& [key, info] : now) {
          ASSERT_EQ(a.hashes.count(key), 1u) << key.ToString();
          EXPECT_EQ(info.content_hash, a.hashes.at(key)) << key.ToString();
          EXPECT_EQ(info.content_hash, a.bytes.at(key)) << "bytes of " << key.ToString();
        }
      } else {
        const int64_t from = static_cast<int64_t>(a.bytes.at(core::TileKey{}));
        const auto before = ListAll(check, 2, from, std::nullopt);
        const auto after = ListAll(check, 2, a.version, std::nullopt);
        std::map<core::TileKey, uint64_t> expected;
        for (const auto& [key, info] : after) {
          const auto it = before.find(key);
          if (it == before.end() || it->second.content_hash != info.content_hash) {
            expected[key] = info.content_hash;
          }
        }
        for (const auto& [key, info] : before) {
          if (after.count(key) == 0) expected[key] = 0;
        }
        EXPECT_EQ(expected, a.hashes);
      }
      ++compared;
    }
  }
  std::cout << "readers: " << compared << " answers compared over " << versions.size()
            << " distinct versions\n";
  EXPECT_GE(versions.size(), 6u) << "the readers must have seen the map change under them";
  EXPECT_GE(compared, static_cast<size_t>(kReaders * 3));
  EXPECT_EQ(server.Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
