// The hybrid pass on the simulated lab map (not part of ctest): full pass and incremental pass
// after one new stop, beside the naive PCL sequence (mapping/baselines/hybrid_baseline.h) on the
// same points; accuracy against the simulator's truth and the paper's size report.
//
//   hybrid_bench [--runs N] [--no-baseline] [--threads N] [--scene PATH] [--stops A,B,C,D]
//                [--sizes N] [--growth-runs N] [--json FILE]
//   hybrid_bench --score-objects OBJECTS.json   the objects a hybridmapd built of the same survey
//                                               (bench/fleet_survey.sh --objects) scored instead
// The map: LMS200 stops along the lab's four routes (9 + 5 + 5 + 5 = 24 stops, ~3.1 M points),
// every scan at its ground-truth pose (docs/hybrid.md); --stops changes the stops per route.
// --sizes N (default 1) also times the full pass and the naive sequence on the first 1/N, 2/N, …
// of the stops (the whole map is the last size): how the pass's cost grows with the map;
// --growth-runs N (default: --runs) runs of each smaller size.
// --json FILE writes the figures per run and that growth (bench/bench_json.h) for
// tools/bench_report.py; the text output stays as it is.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "bench/bench_json.h"
#include "core/hybrid_size.h"
#include "core/stats.h"
#include "mapping/baselines/hybrid_baseline.h"
#include "mapping/hybrid/pass.h"
#include "mapping/testing/hybrid_lab.h"

namespace hybridmap::mapping {
namespace {

using core::Median;

// The objects a hybridmapd built of the survey (the JSON array `hybridmap objects --json`
// prints) scored against the survey's ground truth, as the in-process pass is scored below.
int ScoreServerObjects(const std::string& path, const testing::SimulatedMap& map,
                       const RecognitionLibrary& library) {
  std::ifstream in(path);
  const nlohmann::json json = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (!json.is_array()) {
    std::fprintf(stderr, "%s: not a JSON array of objects (hybridmap objects --json)\n",
                 path.c_str());
    return 2;
  }
  std::vector<core::ObjectInstance> detected;
  for (const nlohmann::json& o : json) {
    core::ObjectInstance d;
    d.id = o.value("id", "");
    d.model_id = o.value("model_id", "");
    const nlohmann::json& pose = o.at("pose");
    d.pose.translation = {pose.value("x", 0.0), pose.value("y", 0.0), pose.value("z", 0.0)};
    d.pose.rotation = Eigen::Quaterniond(pose.value("qw", 1.0), pose.value("qx", 0.0),
                                         pose.value("qy", 0.0), pose.value("qz", 0.0))
                          .normalized();
    d.confidence = o.value("confidence", 0.0);
    detected.push_back(std::move(d));
  }
  const testing::ObjectScore os = testing::ScoreObjects(detected, map.objects, library);
  for (const std::string& l : os.lines) std::printf("  %s\n", l.c_str());
  std::printf(
      "server objects: precision %.3f, recall %.3f (%d true positives of %d library instances, "
      "%d detections, %d on distractors); position error max %.3f m median %.3f m; yaw "
      "error max %.2f deg median %.2f deg\n",
      os.precision, os.recall, os.true_positives, os.truth_library, os.detected,
      os.distractors_labelled, os.max_position_error_m, os.median_position_error_m,
      os.max_yaw_error_deg, os.median_yaw_error_deg);
  return 0;
}

// Column `i` of per-run rows.
std::vector<double> ColumnOf(const std::vector<std::vector<double>>& rows, size_t i) {
  std::vector<double> column;
  for (const std::vector<double>& row : rows) column.push_back(row[i]);
  return column;
}

// The points of the first `stops` scans of the map.
core::PointCloud FirstStops(const testing::SimulatedMap& map, size_t stops) {
  core::PointCloud cloud;
  for (size_t i = 0; i < stops && i < map.scans.size(); ++i) {
    cloud.points.insert(cloud.points.end(), map.scans[i].points.begin(), map.scans[i].points.end());
  }
  return cloud;
}

// Full pass and naive sequence seconds per run on growing prefixes of the map's stops (all but
// the whole map, whose runs the caller measured already), into `json`'s plot "hybrid_cost".
void BenchGrowth(const testing::SimulatedMap& map, const RecognitionLibrary& library,
                 const HybridOptions& o, int runs, int sizes, bool baseline,
                 const std::vector<double>& whole_full, const std::vector<double>& whole_naive,
                 bench::JsonReport* json) {
  std::vector<double> x;
  std::vector<std::vector<double>> full(static_cast<size_t>(runs)), naive(full.size());
  for (int k = 1; k <= sizes; ++k) {
    const size_t stops = map.scans.size() * static_cast<size_t>(k) / static_cast<size_t>(sizes);
    const core::PointCloud cloud = k == sizes ? map.points : FirstStops(map, stops);
    x.push_back(static_cast<double>(cloud.points.size()) / 1e6);
    for (size_t r = 0; r < full.size(); ++r) {
      if (k == sizes) {
        full[r].push_back(whole_full[r]);
        if (baseline) naive[r].push_back(whole_naive[r]);
        continue;
      }
      HybridStats st;
      if (!BuildHybridMap(cloud, library, o, &st).ok()) std::abort();
      full[r].push_back(st.total_s);
      if (baseline) naive[r].push_back(RunNaiveHybridBaseline(cloud, library, o.leaf_m).total_s);
    }
    std::printf(
        "growth: %zu stops, %.2f M points: full pass median %.2f s%s\n", stops, x.back(),
        Median(ColumnOf(full, x.size() - 1)),
        baseline ? absl::StrFormat(", naive %.2f s", Median(ColumnOf(naive, x.size() - 1))).c_str()
                 : "");
  }
  bench::PlotAxes axes;
  axes.title = "Hybrid pass time against map size";
  axes.x_label = "map size (M raw points)";
  axes.y_label = "seconds per pass";
  json->AddPlot("hybrid_cost", axes);
  json->AddLine("hybrid_cost", "ours: full pass", x, full);
  if (baseline) json->AddLine("hybrid_cost", "naive PCL sequence", x, naive);
}

int Main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  int runs = 3, threads = 2, sizes = 1, growth_runs = 0;
  std::string json_path;
  bool baseline = true;
  testing::SimulatedMapOptions mo;
  mo.scene_path = HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json";
  std::string score_objects;  // `hybridmap objects --json` of a map of the same survey
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--score-objects" && i + 1 < argc)
      score_objects = argv[++i];
    else if (a == "--runs" && i + 1 < argc)
      runs = std::max(1, std::stoi(argv[++i]));
    else if (a == "--threads" && i + 1 < argc)
      threads = std::stoi(argv[++i]);
    else if (a == "--no-baseline")
      baseline = false;
    else if (a == "--sizes" && i + 1 < argc)
      sizes = std::max(1, std::stoi(argv[++i]));
    else if (a == "--growth-runs" && i + 1 < argc)
      growth_runs = std::max(1, std::stoi(argv[++i]));
    else if (a == "--json" && i + 1 < argc)
      json_path = argv[++i];
    else if (a == "--stops" && i + 1 < argc) {
      mo.stops_per_route.clear();
      for (absl::string_view n : absl::StrSplit(argv[++i], ','))
        mo.stops_per_route.push_back(std::stoi(std::string(n)));
    } else if (a == "--scene" && i + 1 < argc) {
      mo.scene_path = argv[++i];
      mo.stops_per_route = {8};
    } else {
      std::fprintf(stderr, "unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  absl::StatusOr<testing::SimulatedMap> map = testing::SimulateMap(mo);
  if (!map.ok()) {
    std::fprintf(stderr, "%s\n", map.status().ToString().c_str());
    return 1;
  }
  absl::StatusOr<RecognitionLibrary> library =
      RecognitionLibrary::Load(HYBRIDMAP_SOURCE_DIR "/models");
  if (!library.ok()) {
    std::fprintf(stderr, "%s\n", library.status().ToString().c_str());
    return 1;
  }
  if (!score_objects.empty()) return ScoreServerObjects(score_objects, *map, *library);
  HybridOptions o;
  o.threads = threads;
  for (const core::Pose& p : map->sensor_poses) o.viewpoints.push_back(p.translation.cast<float>());
  std::printf("map: %zu scans, %zu points; %d runs each, %d recognition threads\n",
              map->scans.size(), map->points.size(), runs, threads);

  // Full pass.
  std::vector<double> full;
  core::HybridMap hybrid;
  HybridStats st;
  for (int r = 0; r < runs; ++r) {
    absl::StatusOr<core::HybridMap> h = BuildHybridMap(map->points, *library, o, &st);
    if (!h.ok()) {
      std::fprintf(stderr, "%s\n", h.status().ToString().c_str());
      return 1;
    }
    full.push_back(st.total_s);
    hybrid = *std::move(h);
  }
  std::printf(
      "full pass: median %.2f s (target <= 60 s); last run: downsample %.2f, normals %.2f, "
      "structure %.2f (incl. normals), clusters %.2f, recognition %.2f and meshes %.2f "
      "(summed over workers)\n",
      Median(full), st.downsample_s, st.normals_s, st.structure_s, st.cluster_s, st.recognition_s,
      st.mesh_s);
  std::printf("  %zu -> %zu points; %d planes, %d clusters, %d objects, %d meshes\n",
              st.input_points, st.downsampled_points, st.planes, st.clusters, st.objects,
              st.meshes);
  const testing::StructureScore ss = testing::ScoreStructure(hybrid.planes, map->scene);
  std::printf(
      "structure: floor %s error %.4f m; ceilings %d/%d, max error %.4f m; %d walls, max "
      "normal error %.3f deg\n",
      ss.floor_found ? "found" : "MISSING", ss.floor_error_m, ss.ceilings_found,
      ss.ceilings_expected, ss.max_ceiling_error_m, ss.walls, ss.max_wall_angle_deg);
  const testing::ObjectScore os = testing::ScoreObjects(hybrid.objects, map->objects, *library);
  for (const std::string& l : os.lines) std::printf("  %s\n", l.c_str());
  std::printf(
      "objects: precision %.3f, recall %.3f (%d true positives of %d library instances, "
      "%d detections, %d on distractors); position error max %.3f m median %.3f m; yaw "
      "error max %.2f deg median %.2f deg\n",
      os.precision, os.recall, os.true_positives, os.truth_library, os.detected,
      os.distractors_labelled, os.max_position_error_m, os.median_position_error_m,
      os.max_yaw_error_deg, os.median_yaw_error_deg);
  std::printf("%s", core::FormatHybridSizeReport(
                        core::ComputeHybridSizeReport(map->points.size(), true,
                                                      st.downsampled_points, hybrid))
                        .c_str());

  // Incremental pass after the last stop: the dirty region is where that stop added voxels the
  // map did not have, limited to 4 m around the stop, as the 0.5 m columns holding them.
  const core::PointCloud before = FirstStops(*map, map->scans.size() - 1);
  absl::StatusOr<core::HybridMap> first = BuildHybridMap(before, *library, o);
  if (!first.ok()) {
    std::fprintf(stderr, "%s\n", first.status().ToString().c_str());
    return 1;
  }
  const std::vector<Eigen::AlignedBox3f> dirty =
      testing::NewVoxelCells(before, map->scans.back(), o.leaf_m, 0.5,
                             map->sensor_poses.back().translation.cast<float>(), 4.0);
  Eigen::AlignedBox3f dirty_bounds;
  for (const Eigen::AlignedBox3f& b : dirty) dirty_bounds.extend(b);
  std::vector<double> incremental;
  HybridStats ist;
  core::HybridMap updated;
  for (int r = 0; r < runs; ++r) {
    absl::StatusOr<core::HybridMap> u =
        UpdateHybridMap(map->points, dirty, *first, *library, o, &ist);
    if (!u.ok()) {
      std::fprintf(stderr, "%s\n", u.status().ToString().c_str());
      return 1;
    }
    incremental.push_back(ist.total_s);
    updated = *std::move(u);
  }
  const testing::ObjectScore us = testing::ScoreObjects(updated.objects, map->objects, *library);
  std::printf(
      "incremental pass (dirty: %zu cells of 0.5 m within %.1f x %.1f m around the last "
      "stop): median %.2f s (target <= 5 s), %zu points read, %zu after the voxel grid; "
      "%d clusters recognised, %d unchanged kept; %.1fx faster than the full pass; objects "
      "after it: precision %.3f recall %.3f\n",
      dirty.size(), dirty_bounds.sizes().x(), dirty_bounds.sizes().y(), Median(incremental),
      ist.input_points, ist.downsampled_points, ist.recognised_clusters, ist.reused_clusters,
      Median(full) / Median(incremental), us.precision, us.recall);
  const testing::HybridDifference diff = testing::CompareHybridMaps(updated, hybrid, *library);
  std::printf(
      "  incremental vs full pass over the same map: %d planes unmatched, max %.3f deg / %.4f m; "
      "%d objects unmatched, max %.4f m / %.2f deg\n",
      diff.unmatched_planes, diff.max_plane_angle_deg, diff.max_plane_offset_m,
      diff.unmatched_objects, diff.max_object_position_m, diff.max_object_yaw_deg);
  for (const std::string& l : diff.lines) std::printf("    %s\n", l.c_str());
  std::printf(
      "  incremental last run: downsample %.2f, normals %.2f, structure %.2f, clusters "
      "%.2f, recognition %.2f and meshes %.2f (summed over workers); %d clusters\n",
      ist.downsample_s, ist.normals_s, ist.structure_s, ist.cluster_s, ist.recognition_s,
      ist.mesh_s, ist.clusters);

  std::vector<double> naive;
  if (baseline) {
    NaiveHybridResult nr;
    for (int r = 0; r < runs; ++r) {
      nr = RunNaiveHybridBaseline(map->points, *library, o.leaf_m);
      naive.push_back(nr.total_s);
    }
    std::printf(
        "naive PCL sequence (RANSAC on the whole cloud, Euclidean clusters, VFH nearest "
        "neighbour, GP3 per cluster): median %.2f s; %d planes, %d clusters, %d labelled, "
        "%d triangles; hybrid full pass / naive = %.2f\n",
        Median(naive), nr.planes, nr.clusters, nr.labelled, nr.triangles,
        Median(full) / Median(naive));
  }
  if (json_path.empty()) return 0;
  bench::JsonReport json("hybrid", "Hybrid pass against the naive PCL sequence", argc, argv);
  json.SetRuns(runs);
  json.SetWork(absl::StrFormat("simulated lab, %zu LMS200 stops at their true poses, %.2f M points",
                               map->scans.size(), map->points.size() / 1e6));
  if (baseline) {
    json.AddFigure("full pass over the whole map", "s", false, full,
                   "naive PCL sequence (RANSAC, Euclidean clusters, VFH, GP3), same points", naive);
  }
  json.AddFigure("incremental pass after the last stop", "s", false, incremental,
                 "full pass over the same map", full);
  BenchGrowth(*map, *library, o, growth_runs > 0 ? std::min(growth_runs, runs) : runs, sizes,
              baseline, full, naive, &json);
  return json.Write(json_path) ? 0 : 1;
}

}  // namespace
}  // namespace hybridmap::mapping

int main(int argc, char** argv) { return hybridmap::mapping::Main(argc, argv); }
