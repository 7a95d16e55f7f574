// The hybrid pass on the simulated lab (not part of ctest). Placeholder driver: see below.
#include <cstdio>
#include <string>

#include "server/mapping/hybrid_pass.h"
#include "server/mapping/hybrid_testing.h"

int main(int argc, char** argv) {
  using namespace hybridmap::mapping;
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  testing::SimulatedMapOptions mo;
  mo.scene_path = HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json";
  if (argc > 3) { mo.scene_path = argv[3]; mo.stops_per_route = {8}; }
  absl::StatusOr<testing::SimulatedMap> map = testing::SimulateMap(mo);
  if (!map.ok()) { std::fprintf(stderr, "%s\n", map.status().ToString().c_str()); return 1; }
  absl::StatusOr<RecognitionLibrary> lib = RecognitionLibrary::Load(HYBRIDMAP_SOURCE_DIR "/models");
  if (!lib.ok()) { std::fprintf(stderr, "%s\n", lib.status().ToString().c_str()); return 1; }
  {
    int n = 0;
    for (const auto& q : map->points.points) n += (q.x() > 8 && q.x() < 10 && q.y() > 12.5 && q.y() < 13.1 && q.z() > 0.6 && q.z() < 0.8);
    std::printf("raw points on table_long top: %d; objects in truth %zu\n", n, map->objects.size());
  }
  HybridOptions o;
  for (const auto& p : map->sensor_poses) o.viewpoints.push_back(p.translation.cast<float>());
  if (argc > 1) o.leaf_m = std::stod(argv[1]);
  if (argc > 2) o.threads = std::stoi(argv[2]);
  HybridStats st;
  absl::StatusOr<hybridmap::core::HybridMap> h = BuildHybridMap(map->points, *lib, o, &st);
  if (!h.ok()) { std::fprintf(stderr, "%s\n", h.status().ToString().c_str()); return 1; }
  std::printf("structure %zu remainder %zu\n", st.structure_points, st.remainder_points);
  std::printf("points %zu -> %zu; planes %d clusters %d objects %d meshes %d; %.2f s (ds %.2f normals %.2f st %.2f cl %.2f rec %.2f mesh %.2f)\n",
              st.input_points, st.downsampled_points, st.planes, st.clusters, st.objects, st.meshes,
              st.total_s, st.downsample_s, st.normals_s, st.structure_s, st.cluster_s, st.recognition_s, st.mesh_s);
  for (const auto& p : h->planes) {
    int near = 0;
    for (const auto& q : p.inliers) near += ((q - Eigen::Vector3f(9, 12.8, 0.5)).norm() < 1.2);
    if (near) std::printf("plane %d kind %d has %d inliers near table_long\n", (int)p.id, (int)p.kind, near);
  }
  testing::StructureScore ss = testing::ScoreStructure(h->planes, map->scene);
  for (auto& l : ss.lines) std::printf("%s\n", l.c_str());
  testing::ObjectScore os = testing::ScoreObjects(h->objects, map->objects, *lib);
  for (auto& l : os.lines) std::printf("%s\n", l.c_str());
  std::printf("precision %.3f recall %.3f (tp %d / truth %d, detected %d, distractors %d) max pos %.3f yaw %.2f\n",
              os.precision, os.recall, os.true_positives, os.truth_library, os.detected,
              os.distractors_labelled, os.max_position_error_m, os.max_yaw_error_deg);
  std::printf("%s", FormatHybridSizeReport(ComputeHybridSizeReport(st.input_points, true, st.downsampled_points, *h)).c_str());
  return 0;
}
