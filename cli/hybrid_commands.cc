#include "cli/hybrid_commands.h"

#include <cstdlib>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/cli_common.h"
#include "core/data_dirs.h"
#include "core/hybrid_codec.h"
#include "core/hybrid_size.h"

namespace hybridmap::cli {
namespace {

struct HybridArgs {
  std::string server;
  std::string map_id;
  int64_t version = 0;
  bool json = false;
};

nlohmann::json ObjectJson(const core::ObjectInstance& o) {
  const Eigen::Quaterniond& q = o.pose.rotation;
  return {{"id", o.id},
          {"model_id", o.model_id},
          {"class", o.class_name},
          {"pose",
           {{"x", o.pose.translation.x()},
            {"y", o.pose.translation.y()},
            {"z", o.pose.translation.z()},
            {"qx", q.x()},
            {"qy", q.y()},
            {"qz", q.z()},
            {"qw", q.w()}}},
          {"size", {o.size.x(), o.size.y(), o.size.z()}},
          {"confidence", o.confidence},
          {"cluster_id", o.cluster_id},
          {"fitness_rmse_m", o.fitness_rmse_m}};
}

void PrintObjects(const HybridArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<FetchedHybridMap> fetched =
      FetchHybridMap(client, args.map_id, args.version, /*with_clusters=*/false);
  if (!fetched.ok()) Fail(fetched.status(), kExitFailure);
  std::vector<core::ObjectInstance> objects = fetched->map.objects;
  std::sort(objects.begin(), objects.end(),
            [](const auto& a, const auto& b) { return a.id < b.id; });
  if (args.json) {
    nlohmann::json list = nlohmann::json::array();
    for (const auto& o : objects) list.push_back(ObjectJson(o));
    std::cout << list.dump(2) << "\n";
    return;
  }
  std::cout << absl::StrFormat("%-12s %-18s %-12s %8s %8s %8s %7s %6s\n", "ID", "MODEL", "CLASS",
                               "X", "Y", "Z", "YAW°", "CONF");
  for (const auto& o : objects) {
    const Eigen::Vector3d x = o.pose.rotation * Eigen::Vector3d::UnitX();
    std::cout << absl::StrFormat("%-12s %-18s %-12s %8.3f %8.3f %8.3f %7.1f %6.2f\n", o.id,
                                 o.model_id, o.class_name, o.pose.translation.x(),
                                 o.pose.translation.y(), o.pose.translation.z(),
                                 std::atan2(x.y(), x.x()) * 180.0 / M_PI, o.confidence);
  }
  std::cerr << absl::StrFormat("map %s at version %d: %d objects\n", args.map_id, fetched->version,
                               objects.size());
}

// What `map stats` reports: the sizes as the first paper counts them and what the server stores.
struct MapStats {
  client::MapInfo info;
  int64_t version = 0;              // of the points read (0 asked = latest, resolved)
  uint64_t downsampled_stored = 0;  // encoded bytes of the LOD-0 point tiles
  FetchedHybridMap hybrid;          // the hybrid layers at `version`, clusters included
  core::HybridSizeReport report;
  bool current = false;  // the hybrid pass has covered `version`
};

MapStats FetchStats(const HybridArgs& args) {
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<client::MapInfo> info = client.GetMapInfo(args.map_id);
  if (!info.ok()) Fail(info.status(), kExitFailure);
  client::TileQuery query;
  query.map_id = args.map_id;
  query.layer = core::Layer::kPoints;
  query.lod = 0;
  query.version = args.version;
  absl::StatusOr<client::TileList> points = client.ListTiles(query);
  if (!points.ok()) Fail(points.status(), kExitFailure);
  absl::StatusOr<FetchedHybridMap> hybrid =
      FetchHybridMap(client, args.map_id, points->version, /*with_clusters=*/true);
  if (!hybrid.ok()) Fail(hybrid.status(), kExitFailure);
  MapStats stats;
  // Bytes as the first paper counts them (uncompressed; core/hybrid_size.h): raw = every stored
  // scan's points, downsampled = the LOD-0 points.
  uint64_t downsampled_points = 0;
  for (const auto& t : points->tiles) {
    downsampled_points += t.point_count;
    stats.downsampled_stored += t.bytes;
  }
  stats.report =
      core::ComputeHybridSizeReport(info->points, false, downsampled_points, hybrid->map);
  stats.current = info->hybrid_version == points->version && points->version > 0 &&
                  !info->hybrid_rebuild_pending;
  stats.info = *std::move(info);
  stats.version = points->version;
  stats.hybrid = *std::move(hybrid);
  return stats;
}

void PrintStatsJson(const HybridArgs& args, const MapStats& s) {
  const core::HybridSizeReport& r = s.report;
  std::cout << nlohmann::json{{"map_id", args.map_id},
                              {"version", s.version},
                              {"hybrid_version", s.info.hybrid_version},
                              {"hybrid_current", s.current},
                              {"raw",
                               {{"points", r.raw_points},
                                {"bytes", r.raw_bytes},
                                {"stored_bytes", s.info.bytes}}},
                              {"downsampled",
                               {{"points", r.downsampled_points},
                                {"bytes", r.downsampled_bytes},
                                {"stored_bytes", s.downsampled_stored}}},
                              {"hybrid",
                               {{"bytes", r.hybrid_bytes},
                                {"structure_bytes", r.structure_bytes},
                                {"inlier_points", r.inlier_points},
                                {"inlier_bytes", r.inlier_bytes},
                                {"outline_points", r.outline_points},
                                {"outline_bytes", r.outline_bytes},
                                {"object_bytes", r.object_bytes},
                                {"mesh_bytes", r.mesh_bytes},
                                {"mesh_vertices", r.mesh_vertices},
                                {"mesh_triangles", r.mesh_triangles},
                                {"stored_bytes", s.hybrid.stored_bytes},
                                {"planes", r.planes},
                                {"objects", r.objects},
                                {"meshes", r.meshes}}},
                              {"clusters_not_counted",
                               {{"clusters", r.clusters},
                                {"points", r.cluster_points},
                                {"bytes", r.cluster_bytes},
                                {"stored_bytes", s.hybrid.cluster_stored_bytes}}},
                              {"raw_to_hybrid", r.RawToHybridRatio()},
                              {"raw_to_downsampled", r.RawToDownsampledRatio()}}
                   .dump(2)
            << "\n";
}

void PrintStatsText(const HybridArgs& args, const MapStats& s) {
  const core::HybridSizeReport& r = s.report;
  std::cout << absl::StrFormat(
                   "map %s at version %d (hybrid pass %s)\n", args.map_id, s.version,
                   s.current ? "done" : absl::StrCat("at version ", s.info.hybrid_version))
            << absl::StrFormat("  raw cloud (all scans) %10d points  %10s  (stored Draco %s)\n",
                               r.raw_points, FormatBytes(r.raw_bytes), FormatBytes(s.info.bytes))
            << absl::StrFormat("  downsampled (LOD 0)   %10d points  %10s  (stored Draco %s)\n",
                               r.downsampled_points, FormatBytes(r.downsampled_bytes),
                               FormatBytes(s.downsampled_stored))
            << absl::StrFormat("  hybrid map                               %10s  (stored %s)\n",
                               FormatBytes(r.hybrid_bytes), FormatBytes(s.hybrid.stored_bytes))
            << absl::StrFormat(
                   "    structure  %3d planes   %10s  (inliers %d points %s, outlines "
                   "%d points %s; 2 float32 a point in the plane)\n",
                   r.planes, FormatBytes(r.structure_bytes), r.inlier_points,
                   FormatBytes(r.inlier_bytes), r.outline_points, FormatBytes(r.outline_bytes))
            << absl::StrFormat("    objects    %3d          %10s\n", r.objects,
                               FormatBytes(r.object_bytes))
            << absl::StrFormat("    meshes     %3d          %10s  (%d vertices, %d triangles)\n",
                               r.meshes, FormatBytes(r.mesh_bytes), r.mesh_vertices,
                               r.mesh_triangles)
            << absl::StrFormat(
                   "  clusters   %3d          %10s  (stored %s; %d points; the pass's "
                   "intermediate data, not part of the hybrid map)\n",
                   r.clusters, FormatBytes(r.cluster_bytes),
                   FormatBytes(s.hybrid.cluster_stored_bytes), r.cluster_points)
            << absl::StrFormat("  raw → downsampled %.1fx, raw → hybrid %.1fx\n",
                               r.RawToDownsampledRatio(), r.RawToHybridRatio());
}

void PrintStats(const HybridArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  const MapStats stats = FetchStats(args);
  if (args.json) {
    PrintStatsJson(args, stats);
  } else {
    PrintStatsText(args, stats);
  }
}

}  // namespace

std::string DefaultModelsDir() {
  const char* env = std::getenv("HYBRIDMAP_MODELS");
  if (env != nullptr && *env != '\0') return env;
  const std::string found = core::FindModelsDir();
  return found.empty() ? "models" : found;
}

absl::StatusOr<FetchedHybridMap> FetchHybridMap(client::Client& client, const std::string& map_id,
                                                int64_t version, bool with_clusters) {
  std::vector<core::Layer> layers = {core::Layer::kStructure, core::Layer::kObjects,
                                     core::Layer::kMeshes};
  if (with_clusters) layers.push_back(core::Layer::kClusters);
  return FetchHybridLayers(client, map_id, version, layers);
}

void AddObjectsCommand(CLI::App& app) {
  auto args = std::make_shared<HybridArgs>();
  CLI::App* objects = app.add_subcommand(
      "objects", "recognised library objects of a map (objects layer), like objects.json");
  AddServerOption(*objects, &args->server);
  objects->add_option("map", args->map_id, "map id")->required();
  objects->add_option("--version", args->version, "map version (0: latest)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  objects->add_flag("--json", args->json,
                    "print a JSON array: id, model_id, class, pose, size, confidence");
  objects->callback([args] { PrintObjects(*args); });
}

void AddMapStatsCommand(CLI::App& map) {
  auto args = std::make_shared<HybridArgs>();
  CLI::App* stats = map.add_subcommand(
      "stats", "size report: raw registered cloud → downsampled → hybrid map bytes");
  AddServerOption(*stats, &args->server);
  stats->add_option("map", args->map_id, "map id")->required();
  stats->add_option("--version", args->version, "map version (0: latest)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  stats->add_flag("--json", args->json, "print JSON");
  stats->callback([args] { PrintStats(*args); });
}

}  // namespace hybridmap::cli
