// The hybrid map through the real processes: a map whose hybrid layers are in the store (written
// like the hybrid pass writes them, from the hand-made fixture, so this does not depend on the
// recognition algorithm's accuracy) served by hybridmapd, read by the `hybridmap` CLI: `map info
// --json` (hybrid_version), `objects --json`, `map export` in every format (checked by the
// independent readers), `map stats`; Admin.UploadModel / ListModels with their error codes.
// The last suite runs the daemon's own background pass on a simulated run.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "client/client.h"
#include "core/draco_codec.h"
#include "core/hybrid_codec.h"
#include "core/testing/hybrid_fixture.h"
#include "storage/map_store.h"
#include "tests/testing/server_process.h"
#include "tests/testing/test_store.h"

namespace hybridmap {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr int kScans = 3;
constexpr int kPointsPerScan = 5000;

core::PointCloud ScanCloud(int i) {
  core::PointCloud c;
  for (int k = 0; k < kPointsPerScan; ++k) {
    c.points.emplace_back(0.002f * static_cast<float>(k % 5000),
                          0.5f + 0.3f * static_cast<float>(i), 0.0001f * static_cast<float>(k));
  }
  return c;
}

// The database the daemon serves: 3 registered scans, their points at LOD 0 (version 1) and the
// fixture's hybrid layers committed as a pass over version 1 (version 2).
void BuildDatabase(const std::string& path, size_t* lod0_points) {
  std::unique_ptr<storage::MapStore> store = std::move(*testing::OpenTestStore(path));
  ASSERT_TRUE(store->CreateMap("lab", "hybrid e2e").ok());
  storage::VersionCommit points;
  points.map_name = "lab";
  points.cause = "scans registered";
  core::PointCloud all;
  for (int i = 0; i < kScans; ++i) {
    const core::PointCloud cloud = ScanCloud(i);
    auto enc = core::EncodeDraco(cloud, {});
    ASSERT_TRUE(enc.ok());
    storage::ScanRecord scan;
    scan.map_name = "lab";
    scan.robot_name = "r1";
    scan.session_name = "s1";
    scan.seq = static_cast<uint64_t>(i + 1);
    scan.stamp_ns = 1000 + i;
    scan.codec = "draco";
    scan.codec_version = enc->codec_version;
    scan.point_count = enc->point_count;
    scan.quantization_bits = enc->quantization_bits;
    scan.payload = enc->bytes;
    auto inserted = store->InsertScan(scan);
    ASSERT_TRUE(inserted.ok()) << inserted.status();
    storage::ScanRegistration r;
    r.scan_id = inserted->scan_id;
    points.registrations.push_back(r);
    for (size_t k = 0; k < cloud.size(); k += 2) all.points.push_back(cloud.points[k]);
  }
  *lod0_points = all.size();
  auto enc = core::EncodeDraco(all, {});
  storage::TileWrite tile;
  tile.parts = {{"draco", enc->codec_version, enc->point_count, enc->bytes}};
  points.put_tiles = {tile};
  auto v1 = store->CommitVersion(points);
  ASSERT_TRUE(v1.ok()) << v1.status();

  auto tiles = core::EncodeHybridTiles(core::testing::MakeTestHybridMap(), {});
  ASSERT_TRUE(tiles.ok());
  storage::VersionCommit pass;
  pass.map_name = "lab";
  pass.cause = "hybrid pass";
  pass.hybrid_source_version = *v1;
  for (auto& t : *tiles) {
    storage::TileWrite w;
    w.key = t.key;
    for (auto& p : t.parts) {
      w.parts.push_back(
          {core::kHybridCodecName, core::kHybridCodecVersion, p.point_count, p.payload});
    }
    pass.put_tiles.push_back(w);
  }
  ASSERT_TRUE(store->CommitVersion(pass).ok());
}

std::string BoxPly(float w, float d, float h) {
  const core::TriangleMesh m = core::testing::MakeBox(0, 0, {-w / 2, -d / 2, 0}, {w / 2, d / 2, h});
  std::string s =
      "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\n"
      "property float z\nelement face 12\nproperty list uchar int vertex_indices\n"
      "end_header\n";
  for (const auto& v : m.vertices)
    s += std::to_string(v.x()) + " " + std::to_string(v.y()) + " " + std::to_string(v.z()) + "\n";
  for (const auto& t : m.triangles)
    s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) +
         "\n";
  return s;
}

class HybridE2ETest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    BuildDatabase(dir_->File("map.sqlite"), &lod0_points_);
    server_ = new ServerProcess(HYBRIDMAPD_PATH, dir_->File("map.sqlite"), dir_->path());
    ASSERT_TRUE(
        server_->Start(0, {"--hybrid-pass", "off", "--models", HYBRIDMAP_SOURCE_DIR "/models"}));
  }
  static void TearDownTestSuite() {
    if (server_ != nullptr) {
      EXPECT_EQ(server_->Terminate(), 0);
    }
    delete server_;
    delete dir_;
  }
  static std::string Cli(const std::vector<std::string>& args, int expect = 0) {
    std::vector<std::string> argv = {HYBRIDMAP_CLI_PATH};
    argv.insert(argv.end(), args.begin(), args.end());
    argv.insert(argv.begin() + 3, {"--server", server_->address()});
    std::string out;
    EXPECT_EQ(RunCommand(argv, &out), expect) << out;
    return out;
  }
  static json Checker(const std::string& kind, const std::string& file) {
    std::string out;
    EXPECT_EQ(RunCommand({"/usr/bin/python3", HYBRIDMAP_EXPORT_CHECKER, kind, file}, &out), 0)
        << out;
    return json::parse(out, nullptr, false);
  }

  static TempDir* dir_;
  static ServerProcess* server_;
  static size_t lod0_points_;
};
TempDir* HybridE2ETest::dir_ = nullptr;
ServerProcess* HybridE2ETest::server_ = nullptr;
size_t HybridE2ETest::lod0_points_ = 0;

TEST_F(HybridE2ETest, MapInfoReportsTheHybridVersion) {
  const json info = json::parse(Cli({"map", "info", "lab", "--json"}));
  EXPECT_EQ(info["version"], 2);
  EXPECT_EQ(info["hybrid_version"], 2);
  EXPECT_EQ(info["hybrid_source_version"], 1);
  EXPECT_TRUE(info["hybrid_current"]);
  std::ifstream lib(HYBRIDMAP_SOURCE_DIR "/models/library.json");
  size_t in_library = 0;
  for (const auto& m : json::parse(lib)["models"]) in_library += m.value("in_library", false);
  EXPECT_GE(info["models"].get<size_t>(), in_library);
}

TEST_F(HybridE2ETest, ObjectsJsonHasTheSimulatorShapeAndTheStoredPoses) {
  const json objects = json::parse(Cli({"objects", "lab", "--json"}));
  const core::HybridMap truth = core::testing::MakeTestHybridMap();
  ASSERT_TRUE(objects.is_array());
  ASSERT_EQ(objects.size(), truth.objects.size());
  for (size_t i = 0; i < truth.objects.size(); ++i) {
    const auto& o = objects[i];
    const auto& want = truth.objects[i];
    EXPECT_EQ(o["id"], want.id);
    EXPECT_EQ(o["model_id"], want.model_id);
    EXPECT_EQ(o["class"], want.class_name);
    EXPECT_DOUBLE_EQ(o["pose"]["x"].get<double>(), want.pose.translation.x());
    EXPECT_DOUBLE_EQ(o["pose"]["y"].get<double>(), want.pose.translation.y());
    EXPECT_DOUBLE_EQ(o["pose"]["qz"].get<double>(), want.pose.rotation.z());
    EXPECT_DOUBLE_EQ(o["pose"]["qw"].get<double>(), want.pose.rotation.w());
    EXPECT_DOUBLE_EQ(o["size"][0].get<double>(), want.size.x());
    EXPECT_DOUBLE_EQ(o["confidence"].get<double>(), want.confidence);
  }
  // Version 1 predates the pass: no objects there.
  EXPECT_EQ(json::parse(Cli({"objects", "lab", "--version", "1", "--json"})).size(), 0u);
  Cli({"objects", "nomap", "--json"}, 1);
}

TEST_F(HybridE2ETest, ExportsOpenInIndependentReaders) {
  const core::HybridMap truth = core::testing::MakeTestHybridMap();
  size_t inliers = 0;
  for (const auto& p : truth.planes) inliers += p.inliers.size();
  const std::string models = HYBRIDMAP_SOURCE_DIR "/models";
  for (const bool draco : {false, true}) {
    const std::string glb = dir_->File(draco ? "draco.glb" : "map.glb");
    std::vector<std::string> args = {"map", "export", "lab", "--models", models, glb};
    if (draco) args.insert(args.begin() + 3, "--draco");
    Cli(args);
    std::string report;
    EXPECT_EQ(RunCommand({HYBRIDMAP_NODE, HYBRIDMAP_GLTF_VALIDATOR, glb}, &report), 0) << report;
    const json r = json::parse(report, nullptr, false);
    ASSERT_TRUE(r.is_object()) << report;
    EXPECT_EQ(r["issues"]["numErrors"], 0);
  }
  Cli({"map", "export", "lab", "--models", models, dir_->File("scene.wrl")});
  EXPECT_TRUE(fs::exists(dir_->File("scene_models/chair.wrl")));
  Cli({"map", "export", "lab", "--models", models, dir_->File("scene.xml")});
  const json xml = Checker("xml", dir_->File("scene.xml"));
  EXPECT_EQ(xml["objects"].size(), 2u);
  EXPECT_EQ(xml["layers"]["structure"]["read"]["points"], inliers);
  Cli({"map", "export", "lab", "--hybrid", "--models", models, dir_->File("hybrid.ply")});
  EXPECT_EQ(Checker("ply", dir_->File("hybrid.ply"))["triangles"], 1486 + 1705 + 12);
  Cli({"map", "export", "lab", "--hybrid", "--models", models, dir_->File("hybrid.pcd")});
  EXPECT_GT(Checker("pcd", dir_->File("hybrid.pcd"))["points"].get<size_t>(), inliers);
  // Without --hybrid, pcd is still the registered points.
  Cli({"map", "export", "lab", dir_->File("points.pcd")});
  EXPECT_EQ(Checker("pcd", dir_->File("points.pcd"))["points"], lod0_points_);
  // Version 1 has no hybrid layers: a clear error, nothing written.
  Cli({"map", "export", "lab", "--version", "1", dir_->File("v1.glb")}, 1);
  EXPECT_FALSE(fs::exists(dir_->File("v1.glb")));
  Cli({"map", "export", "lab", dir_->File("x.obj")}, 2);
}

TEST_F(HybridE2ETest, StatsReportRawDownsampledAndHybridBytes) {
  const json s = json::parse(Cli({"map", "stats", "lab", "--json"}));
  EXPECT_EQ(s["raw"]["points"], kScans * kPointsPerScan);
  EXPECT_EQ(s["raw"]["bytes"], kScans * kPointsPerScan * 12);
  EXPECT_EQ(s["downsampled"]["points"], lod0_points_);
  const core::HybridMap truth = core::testing::MakeTestHybridMap();
  // core/hybrid_size.h: a plane is id + kind + 4 float64, its inlier and outline points 2
  // float32 each (in the plane); a mesh 2 ids + 12 B a vertex and a triangle.
  uint64_t structure = 0, inliers = 0;
  for (const auto& p : truth.planes) {
    structure += 8 + 1 + 32 + 8 * (p.inliers.size() + p.outline.size());
    inliers += p.inliers.size();
  }
  EXPECT_EQ(s["hybrid"]["structure_bytes"], structure);
  EXPECT_EQ(s["hybrid"]["inlier_points"], inliers);
  EXPECT_EQ(s["hybrid"]["inlier_bytes"], 8 * inliers);
  ASSERT_EQ(truth.meshes.size(), 1u);
  EXPECT_EQ(s["hybrid"]["mesh_bytes"], 16 + 12 * 8 + 12 * 12);
  EXPECT_EQ(s["hybrid"]["bytes"], s["hybrid"]["structure_bytes"].get<uint64_t>() +
                                      s["hybrid"]["object_bytes"].get<uint64_t>() +
                                      s["hybrid"]["mesh_bytes"].get<uint64_t>());
  EXPECT_EQ(s["clusters_not_counted"]["clusters"], truth.clusters.size());
  EXPECT_EQ(s["hybrid"]["planes"], 4);
  EXPECT_EQ(s["hybrid"]["objects"], 2);
  EXPECT_GT(s["hybrid"]["stored_bytes"].get<uint64_t>(), 0u);
  EXPECT_TRUE(s["hybrid_current"]);
  const std::string text = Cli({"map", "stats", "lab"});
  EXPECT_NE(text.find("raw → hybrid"), std::string::npos) << text;
}

TEST_F(HybridE2ETest, UploadModelAndListModelsWithTheirErrors) {
  client::Client c(client::CreateChannel(server_->address()));
  auto up = c.UploadModel("lab", "crate", "box", BoxPly(0.6f, 0.4f, 0.5f), false);
  ASSERT_TRUE(up.ok()) << up.status();
  EXPECT_EQ(up->vertices, 8u);
  EXPECT_EQ(up->triangles, 12u);
  EXPECT_NEAR(up->size_m.x(), 0.6, 1e-5);
  EXPECT_NEAR(up->size_m.z(), 0.5, 1e-5);
  EXPECT_TRUE(up->uploaded);
  auto list = c.ListModels("lab");
  ASSERT_TRUE(list.ok()) << list.status();
  bool crate = false, chair = false;
  for (const auto& m : *list) {
    if (m.model_id == "crate") crate = m.uploaded;
    if (m.model_id == "chair") chair = !m.uploaded && m.triangles == 1486;
  }
  EXPECT_TRUE(crate);
  EXPECT_TRUE(chair);

  auto code = [&](const std::string& map, const std::string& id, const std::string& mesh,
                  bool replace = false) {
    return c.UploadModel(map, id, "box", mesh, replace).status();
  };
  EXPECT_EQ(code("lab", "crate", BoxPly(1, 1, 1)).code(), absl::StatusCode::kAlreadyExists);
  EXPECT_TRUE(code("lab", "crate", BoxPly(1, 1, 1), true).ok());
  auto builtin = code("lab", "chair", BoxPly(1, 1, 1), true);
  EXPECT_EQ(builtin.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_NE(builtin.message().find("built-in"), std::string::npos) << builtin;
  EXPECT_EQ(code("lab", "bad id!", BoxPly(1, 1, 1)).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code("lab", "empty", "").code(), absl::StatusCode::kInvalidArgument);
  auto garbage = code("lab", "garbage", "solid cube\nfacet normal 0 0 1\n");
  EXPECT_EQ(garbage.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(garbage.message().find("PLY"), std::string::npos) << garbage;
  std::string truncated = BoxPly(1, 1, 1);
  truncated.resize(truncated.size() - 20);
  EXPECT_EQ(code("lab", "cut", truncated).code(), absl::StatusCode::kInvalidArgument);
  auto flat = code("lab", "flat", BoxPly(1, 1, 0));
  EXPECT_EQ(flat.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(flat.message().find("extent"), std::string::npos) << flat;
  EXPECT_EQ(code("lab", "huge", BoxPly(1, 1, 1) + std::string(3 << 20, ' ')).code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(code("nomap", "crate2", BoxPly(1, 1, 1)).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(c.ListModels("nomap").status().code(), absl::StatusCode::kNotFound);
  // The server survived every bad request and still has exactly one uploaded model.
  list = c.ListModels("lab");
  ASSERT_TRUE(list.ok());
  int uploaded = 0;
  for (const auto& m : *list) uploaded += m.uploaded;
  EXPECT_EQ(uploaded, 1);
}

}  // namespace
}  // namespace hybridmap

namespace hybridmap {
namespace {

// The daemon's own background pass on a simulated run: registration first (pass off), then a
// restart with the pass on (it resumes from the database), then one more upload that the pass
// follows incrementally.
class HybridPassE2ETest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string out;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                          HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200",
                          "--stops", "4", "--seed", "5", "--out", dir_.File("run")},
                         &out),
              0)
        << out;
  }
  json Info(const ServerProcess& server) {
    std::string out;
    EXPECT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "info", "--server", server.address(), "lab",
                          "--json"},
                         &out),
              0)
        << out;
    return json::parse(out, nullptr, false);
  }
  // `grid` with its defaults takes its obstacle band from the floor plane (floor + 0.1 m to floor +
  // 2 m) and says so; its free-space fraction is within 5 % of the grid with the band given by
  // hand (0.1..1.8 m; the lab's floor is at z = 0), while every z (the old default) leaves no
  // cell free.
  void ExpectDefaultGridBandsFromTheFloor(const ServerProcess& server) {
    json grids[3];
    const std::vector<std::vector<std::string>> bands = {
        {}, {"--min-z", "0.1", "--max-z", "1.8"}, {"--min-z", "0", "--max-z", "0"}};
    for (size_t i = 0; i < bands.size(); ++i) {
      std::vector<std::string> argv = {HYBRIDMAP_CLI_PATH,
                                       "grid",
                                       "--server",
                                       server.address(),
                                       "lab",
                                       "--json",
                                       "--out",
                                       dir_.File("grid" + std::to_string(i))};
      argv.insert(argv.end(), bands[i].begin(), bands[i].end());
      std::string out;
      ASSERT_EQ(RunCommand(argv, &out), 0) << out;
      grids[i] = json::parse(out);
    }
    const auto free_fraction = [](const json& g) {
      return g["free"].get<double>() / (g["width"].get<double>() * g["height"].get<double>());
    };
    EXPECT_EQ(grids[0]["band"]["source"], "floor");
    EXPECT_NEAR(grids[0]["band"]["floor_z"].get<double>(), 0.0, 0.03);
    EXPECT_NEAR(grids[0]["band"]["min_z"].get<double>(), 0.1, 0.03);
    EXPECT_NEAR(grids[0]["band"]["max_z"].get<double>(), 2.0, 0.03);
    EXPECT_EQ(grids[1]["band"]["source"], "given");
    ASSERT_GT(free_fraction(grids[1]), 0.02);
    EXPECT_NEAR(free_fraction(grids[0]), free_fraction(grids[1]), 0.05 * free_fraction(grids[1]));
    EXPECT_EQ(grids[2]["free"], 0) << "every z: the floor is an obstacle everywhere";
    std::string text;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "grid", "--server", server.address(), "lab", "--out",
                          dir_.File("grid_text")},
                         &text),
              0);
    EXPECT_NE(text.find("obstacle band z 0.10..2.00 m (floor plane at"), std::string::npos) << text;
  }
  bool WaitHybridCurrent(const ServerProcess& server, int timeout_s) {
    for (int i = 0; i < timeout_s * 4; ++i) {
      const json info = Info(server);
      if (info.is_object() && info["hybrid_current"].get<bool>()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
    }
    return false;
  }
  TempDir dir_;
};

TEST_F(HybridPassE2ETest, PassRunsAfterRegistrationResumesAfterRestartAndCommitsOneVersion) {
  const std::string db = dir_.File("map.sqlite");
  std::string out;
  {
    ServerProcess server(HYBRIDMAPD_PATH, db, dir_.path());
    ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off"}));
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server.address(), "lab"},
                         &out),
              0);
    ASSERT_EQ(
        RunCommand({HYBRIDMAP_CLI_PATH, "upload", "--server", server.address(), "--map", "lab",
                    "--robot", "r1", "--sensor", "lms200", "--wait-registered", dir_.File("run")},
                   &out),
        0)
        << out;
    EXPECT_EQ(Info(server)["hybrid_version"], 0);
    server.Kill();  // no clean shutdown: the pass state lives in the database only
  }
  ServerProcess server(HYBRIDMAPD_PATH, db, dir_.path());
  ASSERT_TRUE(
      server.Start(0, {"--models", HYBRIDMAP_SOURCE_DIR "/models", "--hybrid-settle-ms", "200"}));
  const int64_t registered_version = Info(server)["version"];
  ASSERT_TRUE(WaitHybridCurrent(server, 240)) << Info(server).dump(1);
  json info = Info(server);
  EXPECT_EQ(info["version"], registered_version + 1) << "one pass, one version";
  EXPECT_EQ(info["hybrid_version"], info["version"]);
  EXPECT_EQ(info["hybrid_source_version"], registered_version);
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "objects", "--server", server.address(), "lab", "--json"},
                 &out),
      0);
  const json objects = json::parse(out);
  for (const auto& o : objects) {
    EXPECT_TRUE(fs::exists(std::string(HYBRIDMAP_SOURCE_DIR "/models/") +
                           o["model_id"].get<std::string>() + ".ply"))
        << o.dump();
    EXPECT_GT(o["confidence"].get<double>(), 0.0);
  }
  const std::string glb = dir_.File("pass.glb");
  ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "export", "--server", server.address(), "lab",
                        "--models", HYBRIDMAP_SOURCE_DIR "/models", glb},
                       &out),
            0)
      << out;
  ASSERT_EQ(RunCommand({HYBRIDMAP_NODE, HYBRIDMAP_GLTF_VALIDATOR, glb}, &out), 0) << out;
  EXPECT_EQ(Info(server)["hybrid_passes"], 1);

  // Admin.RebuildHybrid: one more full pass over the same points. It reproduces the layers the
  // first (full) pass made, so it commits no version and the objects are the same records.
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "objects", "--server", server.address(), "lab", "--json"},
                 &out),
      0);
  const json before = json::parse(out);
  const int64_t version_before = Info(server)["version"];
  ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "rebuild-hybrid", "--server", server.address(),
                        "lab", "--wait", "--timeout", "240", "--json"},
                       &out),
            0)
      << out;
  const json rebuilt = json::parse(out.substr(out.find('{')), nullptr, false);
  ASSERT_TRUE(rebuilt.is_object()) << out;
  EXPECT_EQ(rebuilt["requested_version"], version_before);
  EXPECT_EQ(rebuilt["hybrid_current"], true);
  EXPECT_EQ(rebuilt["hybrid_rebuild_pending"], false);
  info = Info(server);
  EXPECT_EQ(info["version"], version_before) << "the same points give the same layers";
  EXPECT_EQ(info["hybrid_current"], true);
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "objects", "--server", server.address(), "lab", "--json"},
                 &out),
      0);
  EXPECT_EQ(json::parse(out), before);

  // Its errors, with their exact codes; the daemon keeps serving.
  client::Client c(client::CreateChannel(server.address()));
  EXPECT_EQ(c.RebuildHybrid("nomap").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(c.RebuildHybrid("bad name!").status().code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(c.CreateMap("empty", "").ok());
  const absl::Status empty = c.RebuildHybrid("empty").status();
  EXPECT_EQ(empty.code(), absl::StatusCode::kFailedPrecondition) << empty;
  EXPECT_NE(empty.message().find("no version"), std::string::npos) << empty;
  EXPECT_NE(RunCommand({HYBRIDMAP_CLI_PATH, "map", "rebuild-hybrid", "--server", server.address(),
                        "nomap"},
                       &out),
            0)
      << "an unknown map fails the command (the message goes to stderr)";
  EXPECT_EQ(Info(server)["version"], version_before);
  ExpectDefaultGridBandsFromTheFloor(server);
  EXPECT_EQ(server.Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
