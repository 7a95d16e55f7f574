#include "client/cli/hybrid_commands.h"

#include <cstdlib>
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/cli/cli_common.h"
#include "core/hybrid_codec.h"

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
           {{"x", o.pose.translation.x()}, {"y", o.pose.translation.y()},
            {"z", o.pose.translation.z()}, {"qx", q.x()}, {"qy", q.y()}, {"qz", q.z()},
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
  std::cerr << absl::StrFormat("map %s at version %d: %d objects\n", args.map_id,
                               fetched->version, objects.size());
}

// Bytes as the first paper counts them (uncompressed): a point is 3 float32; a plane 4 float64
// plus its inlier and outline points; an object its strings, pose (7 float64), size and box
// (6 float64); a mesh 3 float32 per vertex and 3 int32 per triangle.
struct SizeReport {
  uint64_t raw_points = 0, raw_bytes = 0, raw_stored_bytes = 0;
  uint64_t downsampled_points = 0, downsampled_bytes = 0, downsampled_stored_bytes = 0;
  uint64_t structure_bytes = 0, object_bytes = 0, mesh_bytes = 0, hybrid_bytes = 0;
  uint64_t hybrid_stored_bytes = 0;
  int planes = 0, objects = 0, meshes = 0;
};

SizeReport ComputeSizes(const client::MapInfo& info, const client::TileList& points,
                        const FetchedHybridMap& hybrid) {
  SizeReport r;
  r.raw_points = info.points;
  r.raw_bytes = info.points * 12;
  r.raw_stored_bytes = info.bytes;
  for (const auto& t : points.tiles) {
    r.downsampled_points += t.point_count;
    r.downsampled_stored_bytes += t.bytes;
  }
  r.downsampled_bytes = r.downsampled_points * 12;
  for (const auto& p : hybrid.map.planes) {
    r.structure_bytes += 4 * 8 + 12 * (p.inliers.size() + p.outline.size());
  }
  for (const auto& o : hybrid.map.objects) {
    r.object_bytes += o.id.size() + o.model_id.size() + o.class_name.size() + 7 * 8 + 3 * 8 + 6 * 8;
  }
  for (const auto& m : hybrid.map.meshes) {
    r.mesh_bytes += 12 * m.vertices.size() + 12 * m.triangles.size();
  }
  r.hybrid_bytes = r.structure_bytes + r.object_bytes + r.mesh_bytes;
  r.hybrid_stored_bytes = hybrid.stored_bytes;
  r.planes = static_cast<int>(hybrid.map.planes.size());
  r.objects = static_cast<int>(hybrid.map.objects.size());
  r.meshes = static_cast<int>(hybrid.map.meshes.size());
  return r;
}

double Ratio(uint64_t a, uint64_t b) { return b == 0 ? 0.0 : static_cast<double>(a) / b; }

void PrintStats(const HybridArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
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
      FetchHybridMap(client, args.map_id, points->version, /*with_clusters=*/false);
  if (!hybrid.ok()) Fail(hybrid.status(), kExitFailure);
  const SizeReport r = ComputeSizes(*info, *points, *hybrid);
  const bool current = info->hybrid_version == points->version && points->version > 0;
  if (args.json) {
    std::cout << nlohmann::json{
                     {"map_id", args.map_id},
                     {"version", points->version},
                     {"hybrid_version", info->hybrid_version},
                     {"hybrid_current", current},
                     {"raw", {{"points", r.raw_points}, {"bytes", r.raw_bytes},
                              {"stored_bytes", r.raw_stored_bytes}}},
                     {"downsampled", {{"points", r.downsampled_points},
                                      {"bytes", r.downsampled_bytes},
                                      {"stored_bytes", r.downsampled_stored_bytes}}},
                     {"hybrid", {{"bytes", r.hybrid_bytes},
                                 {"structure_bytes", r.structure_bytes},
                                 {"object_bytes", r.object_bytes},
                                 {"mesh_bytes", r.mesh_bytes},
                                 {"stored_bytes", r.hybrid_stored_bytes},
                                 {"planes", r.planes},
                                 {"objects", r.objects},
                                 {"meshes", r.meshes}}},
                     {"raw_to_hybrid", Ratio(r.raw_bytes, r.hybrid_bytes)},
                     {"raw_to_downsampled", Ratio(r.raw_bytes, r.downsampled_bytes)}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat("map %s at version %d (hybrid pass %s)\n", args.map_id,
                               points->version,
                               current ? "done" : absl::StrCat("at version ", info->hybrid_version))
            << absl::StrFormat("  raw registered cloud  %10d points  %10s  (stored Draco %s)\n",
                               r.raw_points, FormatBytes(r.raw_bytes),
                               FormatBytes(r.raw_stored_bytes))
            << absl::StrFormat("  downsampled (LOD 0)   %10d points  %10s  (stored Draco %s)\n",
                               r.downsampled_points, FormatBytes(r.downsampled_bytes),
                               FormatBytes(r.downsampled_stored_bytes))
            << absl::StrFormat("  hybrid map                               %10s  (stored %s)\n",
                               FormatBytes(r.hybrid_bytes), FormatBytes(r.hybrid_stored_bytes))
            << absl::StrFormat("    structure  %3d planes   %10s\n", r.planes,
                               FormatBytes(r.structure_bytes))
            << absl::StrFormat("    objects    %3d          %10s\n", r.objects,
                               FormatBytes(r.object_bytes))
            << absl::StrFormat("    meshes     %3d          %10s\n", r.meshes,
                               FormatBytes(r.mesh_bytes))
            << absl::StrFormat("  raw → downsampled %.1fx, raw → hybrid %.1fx\n",
                               Ratio(r.raw_bytes, r.downsampled_bytes),
                               Ratio(r.raw_bytes, r.hybrid_bytes));
}

}  // namespace

std::string DefaultModelsDir() {
  const char* env = std::getenv("HYBRIDMAP_MODELS");
  return env != nullptr && *env != '\0' ? env : "models";
}

absl::StatusOr<FetchedHybridMap> FetchHybridMap(client::Client& client, const std::string& map_id,
                                                int64_t version, bool with_clusters) {
  FetchedHybridMap out;
  out.version = version;
  std::vector<core::Layer> layers = {core::Layer::kStructure, core::Layer::kObjects,
                                     core::Layer::kMeshes};
  if (with_clusters) layers.push_back(core::Layer::kClusters);
  for (core::Layer layer : layers) {
    client::TileQuery query;
    query.map_id = map_id;
    query.layer = layer;
    query.lod = 0;
    query.version = out.version;
    absl::StatusOr<client::TileList> list = client.ListTiles(query);
    if (!list.ok()) return list.status();
    out.version = list->version;  // every layer at the version the first answer resolved
    for (const client::TileInfo& info : list->tiles) {
      absl::StatusOr<client::Tile> tile = client.GetTile(map_id, info.key, out.version);
      if (!tile.ok()) return tile.status();
      ++out.tiles;
      for (size_t i = 0; i < tile->parts.size(); ++i) {
        const client::TilePartData& part = tile->parts[i];
        out.stored_bytes += part.data.size();
        if (part.codec != core::kHybridCodecName) {
          return absl::UnimplementedError(absl::StrCat("tile ", info.key.ToString(), " part ", i,
                                                       ": codec \"", part.codec, "\" is not ",
                                                       core::kHybridCodecName));
        }
        if (absl::Status s = core::DecodeHybridPayload(part.data, {}, &out.map); !s.ok()) {
          return absl::Status(s.code(), absl::StrCat("tile ", info.key.ToString(), " part ", i,
                                                     ": ", s.message()));
        }
      }
    }
  }
  return out;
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
