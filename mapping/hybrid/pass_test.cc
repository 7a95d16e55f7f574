// Tests of the hybrid pass on simulated maps assembled from scans at their *ground-truth* poses
// (isolating the pass from registration; docs/hybrid.md).
#include "mapping/hybrid/pass.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include "core/file_io.h"
#include "mapping/hybrid/internal.h"
#include "mapping/testing/hybrid_lab.h"
#include "sim/model_signatures.h"

namespace hybridmap::mapping {
namespace {

namespace fs = std::filesystem;

const char kModelsDir[] = HYBRIDMAP_SOURCE_DIR "/models";
const char kLabScene[] = HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json";
const char kTestRoom[] = HYBRIDMAP_SOURCE_DIR "/mapping/testing/hybrid_test_room.json";

const RecognitionLibrary& Library() {
  static const RecognitionLibrary* library = [] {
    absl::StatusOr<RecognitionLibrary> l = RecognitionLibrary::Load(kModelsDir);
    EXPECT_TRUE(l.ok()) << l.status();
    return new RecognitionLibrary(l.ok() ? *std::move(l) : RecognitionLibrary());
  }();
  return *library;
}

HybridOptions OptionsFor(const testing::SimulatedMap& map) {
  HybridOptions o;
  for (const core::Pose& p : map.sensor_poses) o.viewpoints.push_back(p.translation.cast<float>());
  return o;
}

void Log(const std::vector<std::string>& lines) {
  for (const std::string& l : lines) std::printf("  %s\n", l.c_str());
}

// The structure targets: floor and ceilings within 2 cm, wall normals within 2°.
void ExpectStructure(const std::vector<core::StructurePlane>& planes, const sim::Scene& scene,
                     int ceilings) {
  const testing::StructureScore ss = testing::ScoreStructure(planes, scene);
  Log(ss.lines);
  EXPECT_TRUE(ss.floor_found);
  EXPECT_LE(ss.floor_error_m, 0.02);
  EXPECT_EQ(ss.ceilings_found, ceilings);
  EXPECT_LE(ss.max_ceiling_error_m, 0.02);
  EXPECT_GE(ss.walls, 4);
  EXPECT_LE(ss.max_wall_angle_deg, 2.0);
}

TEST(HybridOptionsTest, DefaultsAreValidAndBadFieldsAreNamed) {
  EXPECT_TRUE(ValidateHybridOptions(HybridOptions{}).ok());
  HybridOptions o;
  o.leaf_m = 0;
  absl::Status s = ValidateHybridOptions(o);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("leaf_m"), std::string::npos) << s;
  o = HybridOptions{};
  o.min_explained_fraction = 1.5;
  EXPECT_NE(ValidateHybridOptions(o).message().find("min_explained_fraction"), std::string::npos);
  o = HybridOptions{};
  o.min_fitness_score = -0.1;
  EXPECT_NE(ValidateHybridOptions(o).message().find("min_fitness_score"), std::string::npos);
  o = HybridOptions{};
  o.sensor_angular_step_rad = 0;
  EXPECT_NE(ValidateHybridOptions(o).message().find("sensor_angular_step_rad"), std::string::npos);
  o = HybridOptions{};
  o.max_map_tilt_rad = 1.0;  // 57°: walls would be candidates for the map's up
  EXPECT_NE(ValidateHybridOptions(o).message().find("max_map_tilt_rad"), std::string::npos);
  o = HybridOptions{};
  o.max_points_below_floor_fraction = 2;
  EXPECT_NE(ValidateHybridOptions(o).message().find("max_points_below_floor_fraction"),
            std::string::npos);
  o = HybridOptions{};
  o.cluster_tolerance_m = 0.01;  // below the leaf: voxels would never join
  EXPECT_EQ(ValidateHybridOptions(o).code(), absl::StatusCode::kInvalidArgument);
  o = HybridOptions{};
  o.viewpoints.push_back(Eigen::Vector3f(0, std::nanf(""), 0));
  EXPECT_EQ(ValidateHybridOptions(o).code(), absl::StatusCode::kInvalidArgument);
}

TEST(HybridOptionsTest, MinClusterSizeScalesThePapersFigureWithTheLeaf) {
  HybridOptions o;
  o.leaf_m = 0.01;
  EXPECT_EQ(EffectiveMinClusterPoints(o), 800);
  o.leaf_m = 0.02;
  EXPECT_EQ(EffectiveMinClusterPoints(o), 200);
  o.leaf_m = 0.04;
  EXPECT_EQ(EffectiveMinClusterPoints(o), 50);
  o.leaf_m = 0.2;
  EXPECT_EQ(EffectiveMinClusterPoints(o), 30);  // floor
  o.min_cluster_points = 123;
  EXPECT_EQ(EffectiveMinClusterPoints(o), 123);
}

TEST(RecognitionLibraryTest, LoadsTheLibraryButNotTheDistractors) {
  const RecognitionLibrary& library = Library();
  EXPECT_EQ(library.models().size(), 21u);
  ASSERT_NE(library.Find("chair_plastic"), nullptr);
  EXPECT_EQ(library.Find("chair_plastic")->class_name, "chair");
  EXPECT_EQ(library.Find("barrel"), nullptr);
  for (const RecognitionModel& m : library.models()) {
    EXPECT_EQ(m.signatures.size(), 25u) << m.id;  // 24 views + all around, from the .vfh file
    EXPECT_GT(m.surface_points.size(), 100u) << m.id;
    EXPECT_GT(m.size_m.minCoeff(), 0.05f) << m.id;
  }
}

TEST(RecognitionLibraryTest, OperatorsAddModelsFromMeshFilesAndErrorsAreClear) {
  RecognitionLibrary library;
  ASSERT_TRUE(library
                  .AddModelFromMeshFile("my_barrel", "barrel",
                                        std::string(kModelsDir) + "/distractors/barrel.ply")
                  .ok());
  ASSERT_NE(library.Find("my_barrel"), nullptr);
  EXPECT_NEAR(library.Find("my_barrel")->size_m.z(), 0.897, 0.01);
  EXPECT_EQ(library.Find("my_barrel")->signatures.size(), 25u);
  EXPECT_EQ(library
                .AddModelFromMeshFile("my_barrel", "barrel",
                                      std::string(kModelsDir) + "/distractors/barrel.ply")
                .code(),
            absl::StatusCode::kInvalidArgument);  // duplicate id
  EXPECT_EQ(library.AddModelFromMeshFile("x", "x", "/nonexistent.ply").code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(library.AddModel("", "x", ModelMesh{}).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(library.AddModel("empty", "x", ModelMesh{}).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(library.models().size(), 1u);  // unchanged by the failures
  EXPECT_EQ(RecognitionLibrary::Load("/nonexistent").status().code(), absl::StatusCode::kNotFound);
}

TEST(SignatureFileTest, RoundTripAndMalformedFiles) {
  const fs::path dir = fs::temp_directory_path() / "hybridmap_vfh_test";
  fs::create_directories(dir);
  std::vector<VfhSignature> sigs(2);
  for (int i = 0; i < kVfhBins; ++i) {
    sigs[0][i] = i / 308.0f;
    sigs[1][i] = 1.0f / (i + 1);
  }
  ASSERT_TRUE(WriteSignatureFile((dir / "a.vfh").string(), sigs).ok());
  absl::StatusOr<std::vector<VfhSignature>> back = ReadSignatureFile((dir / "a.vfh").string());
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), 2u);
  for (int i = 0; i < kVfhBins; ++i) {
    EXPECT_NEAR((*back)[0][i], sigs[0][i], 1e-6f * (1 + sigs[0][i]));
    EXPECT_NEAR((*back)[1][i], sigs[1][i], 1e-6f * (1 + sigs[1][i]));
  }
  std::ofstream(dir / "bad.vfh") << "hybridmap.vfh 1 3 308\n0 1 2\n";
  EXPECT_EQ(ReadSignatureFile((dir / "bad.vfh").string()).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::ofstream(dir / "other.vfh") << "something else\n";
  EXPECT_EQ(ReadSignatureFile((dir / "other.vfh").string()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ReadSignatureFile((dir / "none.vfh").string()).status().code(),
            absl::StatusCode::kNotFound);
  fs::remove_all(dir);
}

TEST(SignatureFileTest, CommittedSignaturesRegenerateByteForByte) {
  const fs::path out = fs::temp_directory_path() / "hybridmap_vfh_regen";
  fs::remove_all(out);
  absl::StatusOr<int> n = sim::WriteLibrarySignatures(kModelsDir, out.string());
  ASSERT_TRUE(n.ok()) << n.status();
  EXPECT_EQ(*n, 21);
  int compared = 0;
  for (const auto& file : fs::directory_iterator(out)) {
    EXPECT_EQ(core::ReadFile(fs::path(file.path()).string()).value_or(""),
              core::ReadFile(fs::path(fs::path(kModelsDir) / file.path().filename()).string())
                  .value_or(""))
        << file.path().filename();
    ++compared;
  }
  EXPECT_EQ(compared, 21);
  fs::remove_all(out);
}

TEST(HybridPassTest, BadInputIsRejected) {
  core::PointCloud cloud;
  cloud.points = {Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(std::nanf(""), 0, 0)};
  EXPECT_EQ(BuildHybridMap(cloud, RecognitionLibrary(), HybridOptions{}).status().code(),
            absl::StatusCode::kInvalidArgument);
  HybridOptions bad;
  bad.leaf_m = -1;
  EXPECT_EQ(BuildHybridMap(core::PointCloud{}, RecognitionLibrary(), bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(UpdateHybridMap(core::PointCloud{}, Eigen::AlignedBox3f(), core::HybridMap{},
                            RecognitionLibrary(), HybridOptions{})
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  absl::StatusOr<core::HybridMap> empty =
      BuildHybridMap(core::PointCloud{}, RecognitionLibrary(), HybridOptions{});
  ASSERT_TRUE(empty.ok()) << empty.status();
  EXPECT_TRUE(empty->planes.empty() && empty->objects.empty());
}

// The test room surveyed with 8 stops: the full pass over every stop, the full pass without the
// last stop, and the incremental pass after it (dirty: the 0.5 m columns where the last stop
// added voxels). Computed once for the tests below.
struct RoomPasses {
  testing::SimulatedMap map;
  HybridOptions options;
  HybridStats full_stats, incremental_stats;
  absl::StatusOr<core::HybridMap> full, first, updated;
  std::vector<Eigen::AlignedBox3f> dirty;
};

const RoomPasses& Room() {
  static const RoomPasses* passes = [] {
    auto* r = new RoomPasses;
    testing::SimulatedMapOptions mo;
    mo.scene_path = kTestRoom;
    mo.stops_per_route = {8};
    absl::StatusOr<testing::SimulatedMap> map = testing::SimulateMap(mo);
    EXPECT_TRUE(map.ok()) << map.status();
    if (!map.ok()) return r;
    r->map = *std::move(map);
    r->options = OptionsFor(r->map);
    r->full = BuildHybridMap(r->map.points, Library(), r->options, &r->full_stats);
    core::PointCloud before;
    for (size_t i = 0; i + 1 < r->map.scans.size(); ++i) {
      before.points.insert(before.points.end(), r->map.scans[i].points.begin(),
                           r->map.scans[i].points.end());
    }
    r->first = BuildHybridMap(before, Library(), r->options);
    r->dirty = testing::NewVoxelCells(before, r->map.scans.back(), r->options.leaf_m, 0.5,
                                      r->map.sensor_poses.back().translation.cast<float>(), 4.0);
    if (r->first.ok()) {
      r->updated = UpdateHybridMap(r->map.points, r->dirty, *r->first, Library(), r->options,
                                   &r->incremental_stats);
    }
    return r;
  }();
  return *passes;
}

// A room with furniture standing apart: every library object is found with its pose, the
// distractors become meshes, the structure is exact.
TEST(HybridPassTest, TestRoomStructureObjectsAndMeshes) {
  const RoomPasses& room = Room();
  ASSERT_TRUE(room.full.ok()) << room.full.status();
  const core::HybridMap* hybrid = &*room.full;
  const HybridOptions& options = room.options;
  const testing::SimulatedMap* map = &room.map;

  ExpectStructure(hybrid->planes, map->scene, 1);
  EXPECT_LE(testing::ScoreStructure(hybrid->planes, map->scene).max_wall_offset_m, 0.02);
  for (const core::StructurePlane& p : hybrid->planes) {
    EXPECT_NEAR(p.coefficients.head<3>().norm(), 1.0, 1e-9);
    EXPECT_GE(p.outline.size(), 3u);
    if (p.kind != core::PlaneKind::kWall) {
      EXPECT_GE(std::abs(p.coefficients(2)), std::cos(2.0 * M_PI / 180));  // horizontal
    } else {
      EXPECT_LE(std::abs(p.coefficients(2)), std::sin(2.0 * M_PI / 180));  // vertical
    }
  }

  const testing::ObjectScore os = testing::ScoreObjects(hybrid->objects, map->objects, Library());
  Log(os.lines);
  EXPECT_EQ(os.truth_library, 6);
  EXPECT_EQ(os.true_positives, 6);
  EXPECT_EQ(os.detected, 6);
  EXPECT_EQ(os.distractors_labelled, 0);
  EXPECT_LE(os.max_position_error_m, 0.05);
  EXPECT_LE(os.max_yaw_error_deg, 5.0);
  for (const core::ObjectInstance& o : hybrid->objects) {
    EXPECT_GT(o.confidence, 0.5);
    EXPECT_LE(o.fitness_rmse_m, options.max_fitness_rmse_m);
    EXPECT_TRUE((o.bbox_min.array() <= o.pose.translation.array() + 1e-6).all());
  }
  // The distractors (barrel, crate) became meshes.
  int meshes_on_distractors = 0;
  for (const sim::ObjectTruth& t : map->objects) {
    if (t.in_library) continue;
    for (const core::TriangleMesh& m : hybrid->meshes) {
      Eigen::Vector3f c = Eigen::Vector3f::Zero();
      for (const Eigen::Vector3f& v : m.vertices) c += v;
      c /= std::max<size_t>(1, m.vertices.size());
      if ((c.head<2>().cast<double>() - t.position.head<2>()).norm() < 0.4) {
        ++meshes_on_distractors;
        EXPECT_GT(m.triangles.size(), 20u);
        break;
      }
    }
  }
  EXPECT_EQ(meshes_on_distractors, 2);
  EXPECT_EQ(room.full_stats.objects, 6);
}

// The incremental pass after the last stop gives the full pass's result over the same map
// (planes within 1 cm and 0.5°, the same objects within 1 cm and 1°), keeps every id of what
// it did not change, and does work proportional to the change: it reads part of the map and
// runs recognition only on the clusters that changed.
TEST(HybridPassTest, IncrementalPassAfterOneStopEqualsTheFullPassAndKeepsIds) {
  const RoomPasses& room = Room();
  ASSERT_TRUE(room.full.ok()) << room.full.status();
  ASSERT_TRUE(room.first.ok()) << room.first.status();
  ASSERT_TRUE(room.updated.ok()) << room.updated.status();
  ASSERT_FALSE(room.dirty.empty());
  const core::HybridMap& first = *room.first;
  const core::HybridMap& updated = *room.updated;

  const testing::HybridDifference d = testing::CompareHybridMaps(updated, *room.full, Library());
  Log(d.lines);
  std::printf("  incremental vs full: planes %.4f deg / %.4f m, objects %.4f m / %.3f deg\n",
              d.max_plane_angle_deg, d.max_plane_offset_m, d.max_object_position_m,
              d.max_object_yaw_deg);
  EXPECT_EQ(d.unmatched_planes, 0);
  EXPECT_LE(d.max_plane_angle_deg, 0.5);
  EXPECT_LE(d.max_plane_offset_m, 0.01);
  EXPECT_EQ(d.unmatched_objects, 0);
  EXPECT_LE(d.max_object_position_m, 0.01);
  EXPECT_LE(d.max_object_yaw_deg, 1.0);
  ExpectStructure(updated.planes, room.map.scene, 1);
  const testing::ObjectScore us =
      testing::ScoreObjects(updated.objects, room.map.objects, Library());
  Log(us.lines);
  EXPECT_EQ(us.true_positives, 6);
  EXPECT_EQ(us.detected, 6);

  // Stable ids: every plane; every object and cluster carried over or unchanged.
  for (const core::StructurePlane& p : first.planes) {
    bool kept = false;
    for (const core::StructurePlane& q : updated.planes) kept = kept || q.id == p.id;
    EXPECT_TRUE(kept) << "plane " << p.id << " lost its id";
  }
  for (const core::ObjectInstance& o : first.objects) {
    for (const core::ObjectInstance& u : updated.objects) {
      if (u.model_id == o.model_id && (u.pose.translation - o.pose.translation).norm() < 0.1) {
        EXPECT_EQ(u.id, o.id) << o.model_id;
      }
    }
  }
  std::set<std::string> ids;
  for (const core::ObjectInstance& u : updated.objects)
    EXPECT_TRUE(ids.insert(u.id).second) << u.id;

  auto cluster_points = [](const core::HybridMap& m) {
    size_t n = 0;
    for (const core::Cluster& c : m.clusters) n += c.points.size();
    return n;
  };
  auto mesh_vertices = [](const core::HybridMap& m) {
    size_t n = 0;
    for (const core::TriangleMesh& t : m.meshes) n += t.vertices.size();
    return n;
  };
  std::printf(
      "  clusters: incremental %zu (%zu points), full %zu (%zu points); meshes %zu (%zu "
      "vertices) vs %zu (%zu)\n",
      updated.clusters.size(), cluster_points(updated), room.full->clusters.size(),
      cluster_points(*room.full), updated.meshes.size(), mesh_vertices(updated),
      room.full->meshes.size(), mesh_vertices(*room.full));
  // The clutter too, not only planes and objects.
  EXPECT_NEAR(static_cast<double>(cluster_points(updated)),
              static_cast<double>(cluster_points(*room.full)),
              0.01 * static_cast<double>(cluster_points(*room.full)));
  // Proportional work: part of the map read, unchanged clusters not recognised again.
  const HybridStats& st = room.incremental_stats;
  std::printf(
      "  incremental: %zu of %zu points read; %d clusters recognised, %d kept; %.2f s "
      "(full %.2f s)\n",
      st.input_points, room.map.points.size(), st.recognised_clusters, st.reused_clusters,
      st.total_s, room.full_stats.total_s);
  EXPECT_LT(st.input_points, room.map.points.size());
  absl::StatusOr<HybridUpdateRegion> region = PlanHybridUpdate(room.dirty, first, room.options);
  ASSERT_TRUE(region.ok()) << region.status();
  EXPECT_LT(region->recomputed_clusters.size(), first.clusters.size());
  EXPECT_LT(st.recognised_clusters, room.full_stats.clusters);
}

// The targets on the default lab (structure and objects). The full survey (~3 M points)
// runs in bench/hybrid_bench; here the east part of the lab (corridor end and room), surveyed
// along route 2: structure, and the objects against the targets.
// Simulated and passed once for both tests (about 15 s).
const testing::SimulatedMap& EastLab() {
  static const testing::SimulatedMap* map = [] {
    testing::SimulatedMapOptions mo;
    mo.scene_path = kLabScene;
    mo.stops_per_route = {0, 0, 8};
    mo.crop = Eigen::AlignedBox2d(Eigen::Vector2d(18.2, 0.0), Eigen::Vector2d(30.0, 15.0));
    absl::StatusOr<testing::SimulatedMap> m = testing::SimulateMap(mo);
    EXPECT_TRUE(m.ok()) << m.status();
    return new testing::SimulatedMap(m.ok() ? *std::move(m) : testing::SimulatedMap{});
  }();
  return *map;
}

const absl::StatusOr<core::HybridMap>& EastLabHybrid() {
  static const absl::StatusOr<core::HybridMap>* hybrid = new absl::StatusOr<core::HybridMap>(
      BuildHybridMap(EastLab().points, Library(), OptionsFor(EastLab())));
  return *hybrid;
}

TEST(HybridLabTest, EastLabStructureWithinTwoCentimetresAndTwoDegrees) {
  const absl::StatusOr<core::HybridMap>& hybrid = EastLabHybrid();
  ASSERT_TRUE(hybrid.ok()) << hybrid.status();
  ExpectStructure(hybrid->planes, EastLab().scene, 2);  // corridor 2.8 m and room 3.0 m
}

// Precision, recall, pose of every true positive, distractors (docs/hybrid.md, recognition).
TEST(HybridLabTest, EastLabObjectsPrecisionRecallAndPose) {
  const absl::StatusOr<core::HybridMap>& hybrid = EastLabHybrid();
  ASSERT_TRUE(hybrid.ok()) << hybrid.status();
  const testing::ObjectScore os =
      testing::ScoreObjects(hybrid->objects, EastLab().objects, Library());
  Log(os.lines);
  EXPECT_EQ(os.truth_library, 14);
  EXPECT_GE(os.precision, 0.95);
  EXPECT_GE(os.recall, 0.90);
  EXPECT_LE(os.max_position_error_m, 0.05);
  EXPECT_LE(os.max_yaw_error_deg, 5.0);
  EXPECT_EQ(os.distractors_labelled, 0);
}

// The west part of the lab (x <= 8 m, corridor included; every route's stops, the
// points cropped): the row of two bookcases against the north wall (a cupboard 9 cm wider
// explains more of it: settled by the joint explanation), fire_extinguisher_2 inside the strip of
// wall residue along the corridor (8 m here, 10.5 m in the whole lab: split at the residue), the
// desk group. Fails on the pass without those fixes (precision 0.92, recall 0.80, a 92° yaw).
TEST(HybridLabTest, WestLabObjectsPrecisionRecallAndPose) {
  testing::SimulatedMapOptions mo;
  mo.scene_path = kLabScene;
  mo.crop = Eigen::AlignedBox2d(Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(8.0, 15.0));
  absl::StatusOr<testing::SimulatedMap> map = testing::SimulateMap(mo);
  ASSERT_TRUE(map.ok()) << map.status();
  absl::StatusOr<core::HybridMap> hybrid = BuildHybridMap(map->points, Library(), OptionsFor(*map));
  ASSERT_TRUE(hybrid.ok()) << hybrid.status();
  const testing::ObjectScore os = testing::ScoreObjects(hybrid->objects, map->objects, Library());
  Log(os.lines);
  EXPECT_EQ(os.truth_library, 15);
  for (const char* id : {"bookcase_1", "bookcase_2", "fire_extinguisher_2"}) {
    bool found = false;
    for (const std::string& l : os.lines)
      found = found || l.rfind(std::string("ok     ") + id + " (", 0) == 0;
    EXPECT_TRUE(found) << id;
  }
  EXPECT_GE(os.precision, 0.95);
  EXPECT_GE(os.recall, 0.90);
  EXPECT_LE(os.max_position_error_m, 0.05);
  EXPECT_LE(os.max_yaw_error_deg, 5.0);
  EXPECT_EQ(os.distractors_labelled, 0);
}

}  // namespace
}  // namespace hybridmap::mapping

namespace hybridmap::mapping {
namespace {

// Two ceilings 20 cm apart, seen in patches as a range sensor sees far ceilings: a corridor's at
// 2.8 m and the next room's at 3.0 m, 7 m apart along x. A plane tilted by 1.6°, within the 2°
// RANSAC allows a horizontal model, runs through both patches and holds more points than either
// alone, so RANSAC picks it. Forced horizontal through the mean of its inliers (2.9 m), it took
// neither (the demo's lab map lost its corridor ceiling that way); each must come out whole at
// its height.
TEST(HybridPassTest, ATiltedRansacModelThroughTwoCeilingsYieldsBoth) {
  std::mt19937 rng(3);
  std::normal_distribution<float> noise(0.0f, 0.01f);
  internal::Points points;
  const float step = 0.04f;
  size_t corridor = 0, room = 0;
  for (float x = 0; x < 9.0f; x += step) {
    for (float y = 0; y < 2.5f; y += step) {
      points.emplace_back(x, y, noise(rng));  // floor
      if (x < 1.0f) {
        points.emplace_back(x, y, 2.8f + noise(rng));
        ++corridor;
      } else if (x >= 7.0f && x < 7.8f) {
        points.emplace_back(x, y, 3.0f + noise(rng));
        ++room;
      }
    }
  }
  HybridOptions o;
  const internal::Points normals = internal::EstimateNormals(points, o.normal_radius_m);
  std::vector<int> remainder;
  const std::vector<core::StructurePlane> planes = internal::ExtractPlanes(
      points, normals, o, &remainder, std::numeric_limits<double>::quiet_NaN());
  size_t found_corridor = 0, found_room = 0;
  for (const core::StructurePlane& p : planes) {
    if (p.kind != core::PlaneKind::kCeiling) continue;
    const double height = -p.coefficients(3) / p.coefficients(2);
    std::printf("  ceiling at %.3f m, %zu inliers\n", height, p.inliers.size());
    if (std::abs(height - 2.8) <= 0.01) found_corridor += p.inliers.size();
    if (std::abs(height - 3.0) <= 0.01) found_room += p.inliers.size();
  }
  // A ±3 cm band holds 99.7 % of σ 1 cm noise.
  EXPECT_GE(static_cast<double>(found_corridor), 0.95 * static_cast<double>(corridor));
  EXPECT_GE(static_cast<double>(found_room), 0.95 * static_cast<double>(room));
}

// The floor is the lowest large horizontal plane with nothing below it: a table top alone is
// one. An incremental pass over a region whose floor points the map's floor explained already
// sees just that, so when the map has its floor no other is searched.
TEST(HybridPassTest, NoSecondFloorWhenTheMapHasItsFloor) {
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0.0f, 0.005f);
  internal::Points points;
  const float step = 0.04f;
  for (float x = 0; x < 2.0f; x += step) {
    for (float y = 0; y < 1.0f; y += step) points.emplace_back(x, y, 0.75f + noise(rng));
  }
  HybridOptions o;
  const internal::Points normals = internal::EstimateNormals(points, o.normal_radius_m);
  auto floors = [&](bool floor_known) {
    std::vector<int> remainder;
    int n = 0;
    for (const core::StructurePlane& p : internal::ExtractPlanes(
             points, normals, o, &remainder, std::numeric_limits<double>::quiet_NaN(),
             Eigen::Vector3d::UnitZ(), floor_known)) {
      n += p.kind == core::PlaneKind::kFloor;
    }
    return n;
  };
  EXPECT_EQ(floors(false), 1);
  EXPECT_EQ(floors(true), 0);
}

// A room as a real map frame shows it: tilted by 2.5° (a map registered without gravity), with
// returns 0.74 m below its floor (a floor grate; more than the 0.1 % the map's robust bottom
// ignores). Fitted exactly level in the map frame, the floor and the ceiling came out as slabs
// of themselves, the walls as strips, and the floor was missed. In the level frame: one floor,
// one ceiling, one wall per face, each with the surface's own normal and all of its points.
TEST(HybridPassTest, ATiltedRoomIsOneFloorOneCeilingAndOneWallPerFace) {
  std::mt19937 rng(5);
  std::normal_distribution<float> noise(0.0f, 0.01f);
  const float step = 0.04f, lx = 8.0f, ly = 5.0f, lz = 3.0f;
  const Eigen::Matrix3f tilt = Eigen::AngleAxisf(2.5f * static_cast<float>(M_PI) / 180,
                                                 Eigen::Vector3f(1, 2, 0).normalized())
                                   .toRotationMatrix();
  internal::Points points;
  auto add = [&](float x, float y, float z) {
    points.push_back(tilt * Eigen::Vector3f(x + noise(rng), y + noise(rng), z + noise(rng)));
  };
  size_t floor_points = 0;
  for (float x = step / 2; x < lx; x += step) {
    for (float y = step / 2; y < ly; y += step) {
      add(x, y, 0);
      add(x, y, lz);
      ++floor_points;
    }
  }
  for (float z = step / 2; z < lz; z += step) {
    for (float x = step / 2; x < lx; x += step) {
      add(x, 0, z);
      add(x, ly, z);
    }
    for (float y = step / 2; y < ly; y += step) {
      add(0, y, z);
      add(lx, y, z);
    }
  }
  size_t grate = 0;
  for (float x = 3; x < 3.6f; x += step) {
    for (float y = 2; y < 2.6f; y += step) {
      add(x, y, -0.74f);
      ++grate;
    }
  }
  ASSERT_GT(static_cast<double>(grate), 0.001 * static_cast<double>(points.size()));

  HybridOptions o;
  const internal::Points normals = internal::EstimateNormals(points, o.normal_radius_m);
  const Eigen::Vector3d up = internal::EstimateUp(normals, o);
  const Eigen::Vector3d true_up = (tilt * Eigen::Vector3f::UnitZ()).cast<double>();
  std::printf("  up %.3f° from the room's\n",
              std::acos(std::min(1.0, up.dot(true_up))) * 180 / M_PI);
  // Noisy point normals (8 cm radius, σ 1 cm): the up is good to a fraction of the 2° plane
  // tolerance; the planes then take their own normals by least squares (below).
  EXPECT_LE(std::acos(std::min(1.0, up.dot(true_up))), 0.5 * M_PI / 180);
  std::vector<int> remainder;
  const std::vector<core::StructurePlane> planes = internal::ExtractPlanes(
      points, normals, o, &remainder, std::numeric_limits<double>::quiet_NaN());
  // Floor: through the origin, facing up; ceiling: 3 m up, facing down; walls facing in.
  struct Face {
    core::PlaneKind kind;
    Eigen::Vector3f normal;  // room frame
    double offset;
    int found = 0;
  };
  std::vector<Face> faces = {
      {core::PlaneKind::kFloor, {0, 0, 1}, 0}, {core::PlaneKind::kCeiling, {0, 0, -1}, lz},
      {core::PlaneKind::kWall, {1, 0, 0}, 0},  {core::PlaneKind::kWall, {-1, 0, 0}, lx},
      {core::PlaneKind::kWall, {0, 1, 0}, 0},  {core::PlaneKind::kWall, {0, -1, 0}, ly}};
  for (const core::StructurePlane& p : planes) {
    std::printf("  kind %d n (%.4f %.4f %.4f) d %.4f, %zu inliers\n", static_cast<int>(p.kind),
                p.coefficients(0), p.coefficients(1), p.coefficients(2), p.coefficients(3),
                p.inliers.size());
    bool matched = false;
    for (Face& f : faces) {
      const Eigen::Vector3d n = (tilt * f.normal).cast<double>();
      if (p.kind != f.kind || p.coefficients.head<3>().dot(n) < std::cos(0.5 * M_PI / 180) ||
          std::abs(p.coefficients(3) - f.offset) > 0.01) {
        continue;
      }
      ++f.found;
      matched = true;
      if (f.kind == core::PlaneKind::kFloor) {
        // A ±3 cm band holds 99.7 % of σ 1 cm noise.
        EXPECT_GE(static_cast<double>(p.inliers.size()), 0.95 * static_cast<double>(floor_points));
      }
    }
    EXPECT_TRUE(matched) << "a plane on no face of the room";
  }
  for (const Face& f : faces) {
    EXPECT_EQ(f.found, 1) << "face of kind " << static_cast<int>(f.kind) << " at " << f.offset;
  }
}

}  // namespace
}  // namespace hybridmap::mapping
