// A written run is what `hybridmap upload` reads, and the same seed writes the same bytes.
#include "sim/run_writer.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "core/file_io.h"
#include "io/scan_io.h"
#include "nlohmann/json.hpp"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;
const char kLabScene[] = HYBRIDMAP_SIM_DIR "/scenes/lab.json";

absl::Status Write(uint64_t seed, const fs::path& out) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  if (!scene.ok()) return scene.status();
  SimulationOptions o;
  o.sensor = SensorType::kSr4000;
  o.mode = RunMode::kContinuous;
  o.frames = 5;
  o.seed = seed;
  auto sim = Simulator::Create(*scene, o);
  if (!sim.ok()) return sim.status();
  return WriteRun(**sim, o, kLabScene, out.string());
}

TEST(RunWriterTest, WritesAnUploadDirectoryAndTheSameSeedGivesTheSameBytes) {
  const fs::path base =
      fs::temp_directory_path() /
      ("hybridmap_sim_run_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()));
  fs::remove_all(base);
  ASSERT_TRUE(Write(7, base / "a").ok());
  ASSERT_TRUE(Write(7, base / "b").ok());
  ASSERT_TRUE(Write(8, base / "c").ok());
  for (const char* name : {"scan_000001.pcd", "scan_000005.pcd", "poses.txt", "groundtruth.txt",
                           "extrinsic.txt", "objects.json", "lab.json", "simulation.json"}) {
    ASSERT_TRUE(fs::exists(base / "a" / name)) << name;
    EXPECT_EQ(core::ReadFile((base / "a" / name).string()).value_or(""),
              core::ReadFile((base / "b" / name).string()).value_or(""))
        << name;
  }
  EXPECT_NE(core::ReadFile((base / "a" / "scan_000003.pcd").string()).value_or(""),
            core::ReadFile((base / "c" / "scan_000003.pcd").string()).value_or(""));
  // Read back with the functions `hybridmap upload` uses.
  auto files = io::ListScanFiles((base / "a").string());
  ASSERT_TRUE(files.ok()) << files.status();
  EXPECT_EQ(files->size(), 5u);
  auto poses = io::ReadTumFile((base / "a" / "poses.txt").string());
  auto truth = io::ReadTumFile((base / "a" / "groundtruth.txt").string());
  ASSERT_TRUE(poses.ok() && truth.ok());
  ASSERT_EQ(poses->size(), 5u);
  ASSERT_EQ(truth->size(), 5u);
  for (size_t i = 0; i < 5; ++i) EXPECT_EQ((*poses)[i].stamp_ns, (*truth)[i].stamp_ns);
  EXPECT_EQ((*poses)[0].pose.translation, (*truth)[0].pose.translation);
  auto extrinsic = io::ReadExtrinsicFile((base / "a" / "extrinsic.txt").string());
  ASSERT_TRUE(extrinsic.ok());
  EXPECT_NEAR(extrinsic->translation.x(), -0.77, 1e-9);
  auto cloud = io::ReadScanFile(files->front());
  ASSERT_TRUE(cloud.ok()) << cloud.status();
  EXPECT_GT(cloud->size(), 20000u);
  EXPECT_TRUE(cloud->has_intensity());
  const nlohmann::json objects =
      nlohmann::json::parse(core::ReadFile((base / "a" / "objects.json").string()).value_or(""));
  ASSERT_TRUE(objects.is_array());
  EXPECT_GE(objects.size(), 30u);
  for (const char* key : {"id", "model_id", "class", "in_library", "pose", "size"}) {
    EXPECT_TRUE(objects[0].contains(key)) << key;
  }
  for (const char* key : {"x", "y", "z", "qx", "qy", "qz", "qw"})
    EXPECT_TRUE(objects[0]["pose"].contains(key));
  EXPECT_EQ(fs::file_size(base / "a" / "labels" / "scan_000001.labels"), 4 * cloud->size());
  const nlohmann::json legend = nlohmann::json::parse(
      core::ReadFile((base / "a" / "labels" / "surfaces.json").string()).value_or(""));
  EXPECT_EQ(legend["surfaces"][0], "structure");
  EXPECT_EQ(legend["surfaces"].size(), 1 + objects.size());
  const nlohmann::json info =
      nlohmann::json::parse(core::ReadFile((base / "a" / "simulation.json").string()).value_or(""));
  EXPECT_EQ(info["odom_frame"], "map");
  EXPECT_NEAR(info["route"]["route_length_m"].get<double>(), 33.6, 0.1);  // the lab's route 0
  EXPECT_FALSE(fs::exists(base / "a" / "people.json"));  // people stand still unless asked
  fs::remove_all(base);
}

TEST(RunWriterTest, MovingPeopleAreRecordedAtEveryStamp) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o;
  o.sensor = SensorType::kSr4000;
  o.mode = RunMode::kContinuous;
  o.frames = 3;
  o.people = true;
  auto sim = Simulator::Create(*scene, o);
  ASSERT_TRUE(sim.ok());
  const nlohmann::json people = nlohmann::json::parse(PeopleJson(**sim));
  ASSERT_EQ(people.size(), scene->people.size());
  ASSERT_EQ(people[0]["track"].size(), 3u);
  // person_1 walks from (4, 10.2) at 0.8 m/s; frame 2 is 0.2 s later: 16 cm further.
  EXPECT_NEAR(people[0]["track"][0]["x"].get<double>(), 4.0, 1e-9);
  EXPECT_NEAR(people[0]["track"][2]["x"].get<double>(), 4.16, 1e-9);
  EXPECT_EQ(people[0]["track"][2]["t_ns"].get<int64_t>(), 1'200'000'000);
}

}  // namespace
}  // namespace hybridmap::sim
