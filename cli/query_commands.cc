// `hybridmap tiles|diff|watch|grid`: reading a map at a version (docs/query.md).
#include <pthread.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "cli/hybrid_commands.h"
#include "client/client.h"
#include "client/region_replica.h"
#include "core/draco_codec.h"

namespace hybridmap::cli {
namespace {

struct QueryArgs {
  std::string server;
  std::string map_id;
  std::vector<std::string> layers;
  int lod = 0;
  int diff_lod = -1;  // diff: -1 = every LOD
  int64_t version = 0;
  int64_t from_version = 0;
  std::string bbox;
  bool json = false;
  // watch
  bool from_latest = false;
  int64_t count = 0;
  double duration_s = 0.0;
  std::string replica_dir;  // watch --replica
  // grid / render
  double resolution_m = 0.05;
  double min_z = 0.0;
  double max_z = 0.0;
  bool band_given = false;      // grid: --min-z or --max-z given
  double robot_height_m = 2.0;  // grid: the default band's top above the floor
  double max_range_m = 0.0;
  std::string out;
};

std::string HashHex(uint64_t hash) { return absl::StrFormat("%016x", hash); }

nlohmann::json KeyJson(const core::TileKey& key) {
  return {{"layer", core::LayerName(key.layer)},
          {"lod", key.lod},
          {"ix", key.ix},
          {"iy", key.iy},
          {"iz", key.iz}};
}

std::optional<client::BoundingBox> BoxArg(const QueryArgs& args) {
  if (args.bbox.empty()) return std::nullopt;
  absl::StatusOr<client::BoundingBox> box = ParseBox(args.bbox);
  if (!box.ok()) Fail(box.status(), kExitBadArguments);
  return *box;
}

std::vector<core::Layer> LayersArg(const QueryArgs& args) {
  std::vector<core::Layer> layers;
  for (const std::string& name : args.layers) {
    core::Layer layer;
    if (!core::ParseLayer(name, &layer)) {
      Fail(absl::InvalidArgumentError(absl::StrCat("--layer '", name, "' is not a known layer")),
           kExitBadArguments);
    }
    layers.push_back(layer);
  }
  return layers;
}

void CheckMap(const QueryArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
}

// --- tiles ------------------------------------------------------------------------------------

void Tiles(const QueryArgs& args) {
  CheckMap(args);
  client::Client client(client::CreateChannel(args.server));
  std::vector<core::Layer> layers = LayersArg(args);
  if (layers.empty()) layers = {core::Layer::kPoints};
  client::TileQuery query;
  query.map_id = args.map_id;
  query.bbox = BoxArg(args);
  query.lod = args.lod;
  query.version = args.version;
  // One version for every layer: the first answer fixes it.
  std::vector<client::TileInfo> tiles;
  int64_t version = args.version;
  double edge = 0.0;
  for (const core::Layer layer : layers) {
    query.layer = layer;
    query.version = version;
    absl::StatusOr<client::TileList> list = client.ListTiles(query);
    if (!list.ok()) Fail(list.status(), kExitFailure);
    version = list->version;
    edge = list->tile_edge_m;
    tiles.insert(tiles.end(), list->tiles.begin(), list->tiles.end());
  }
  uint64_t bytes = 0, points = 0;
  for (const client::TileInfo& t : tiles) {
    bytes += t.bytes;
    points += t.point_count;
  }
  if (args.json) {
    nlohmann::json list = nlohmann::json::array();
    for (const client::TileInfo& t : tiles) {
      list.push_back({{"key", KeyJson(t.key)},
                      {"parts", t.parts},
                      {"bytes", t.bytes},
                      {"point_count", t.point_count},
                      {"content_hash", HashHex(t.content_hash)},
                      {"written_in_version", t.written_in_version}});
    }
    std::cout << nlohmann::json{{"map_id", args.map_id},
                                {"version", version},
                                {"tile_edge_m", edge},
                                {"tiles", list}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat("map %s version %d: %d tiles, %s, %d points (tile edge %g m)\n",
                               args.map_id, version, tiles.size(), FormatBytes(bytes), points,
                               edge);
  if (tiles.empty()) return;
  std::cout << absl::StrFormat("%-28s %5s %10s %9s %-16s %s\n", "TILE", "PARTS", "BYTES", "POINTS",
                               "HASH", "WRITTEN");
  for (const client::TileInfo& t : tiles) {
    std::cout << absl::StrFormat("%-28s %5d %10d %9d %-16s %d\n", t.key.ToString(), t.parts,
                                 t.bytes, t.point_count, HashHex(t.content_hash),
                                 t.written_in_version);
  }
}

// --- diff -------------------------------------------------------------------------------------

void Diff(const QueryArgs& args) {
  CheckMap(args);
  client::Client client(client::CreateChannel(args.server));
  client::DiffQuery query;
  query.map_id = args.map_id;
  query.from_version = args.from_version;
  query.to_version = args.version;
  query.bbox = BoxArg(args);
  query.layers = LayersArg(args);
  if (args.diff_lod >= 0) query.lods = {args.diff_lod};
  absl::StatusOr<client::MapDiff> diff = client.GetDiff(query);
  if (!diff.ok()) Fail(diff.status(), kExitFailure);
  if (args.json) {
    nlohmann::json changes = nlohmann::json::array();
    for (const client::TileChange& c : diff->tiles) {
      changes.push_back({{"kind", client::ChangeKindName(c.kind)},
                         {"key", KeyJson(c.key)},
                         {"from_hash", HashHex(c.from_hash)},
                         {"to_hash", HashHex(c.to_hash)},
                         {"to_bytes", c.to_bytes},
                         {"written_in_version", c.written_in_version}});
    }
    const auto record = [](const client::ObjectRecord& o) {
      const Eigen::Vector3d& p = o.pose.translation;
      return nlohmann::json{{"class", o.class_name},
                            {"model_id", o.model_id},
                            {"position", {p.x(), p.y(), p.z()}},
                            {"score", o.score}};
    };
    nlohmann::json objects = nlohmann::json::array();
    for (const client::ObjectChange& c : diff->objects) {
      nlohmann::json change{{"kind", client::ChangeKindName(c.kind)}, {"object_id", c.object_id}};
      if (c.from.has_value()) change["from"] = record(*c.from);
      if (c.to.has_value()) change["to"] = record(*c.to);
      objects.push_back(std::move(change));
    }
    std::cout << nlohmann::json{{"map_id", diff->map_id},
                                {"from_version", diff->from_version},
                                {"to_version", diff->to_version},
                                {"tiles", changes},
                                {"objects", objects}}
                     .dump(2)
              << "\n";
    return;
  }
  size_t counts[3] = {0, 0, 0};
  for (const client::TileChange& c : diff->tiles) ++counts[static_cast<int>(c.kind)];
  std::cout << absl::StrFormat("map %s %d -> %d: %d added, %d changed, %d removed\n", diff->map_id,
                               diff->from_version, diff->to_version, counts[0], counts[1],
                               counts[2]);
  for (const client::TileChange& c : diff->tiles) {
    std::cout << absl::StrFormat(
        "%-8s %-28s %s\n", client::ChangeKindName(c.kind), c.key.ToString(),
        c.kind == client::ChangeKind::kRemoved
            ? std::string()
            : absl::StrCat(FormatBytes(c.to_bytes), ", written in ", c.written_in_version));
  }
  for (const client::ObjectChange& c : diff->objects) {
    const client::ObjectRecord& o = c.to.has_value() ? *c.to : *c.from;
    const Eigen::Vector3d& p = o.pose.translation;
    std::cout << absl::StrFormat("%-8s object %s (%s, %s) at %.2f, %.2f, %.2f\n",
                                 client::ChangeKindName(c.kind), c.object_id, o.class_name,
                                 o.model_id, p.x(), p.y(), p.z());
  }
}

// --- watch ------------------------------------------------------------------------------------

// One line (or JSON object) per replica update; the latency is from the version's commit when
// the server gave its time, else from the event's arrival.
void PrintReplicaUpdate(const client::ReplicaUpdate& u, size_t tiles, bool json) {
  const auto ms_since = [&](int64_t ns) {
    const int64_t applied_ns =
        std::chrono::duration_cast<std::chrono::nanoseconds>(u.applied.time_since_epoch()).count();
    return static_cast<double>(applied_ns - ns) / 1e6;
  };
  const bool from_commit = u.commit_ns > 0;
  const bool timed = !u.initial;
  const double latency_ms =
      !timed ? 0.0
             : ms_since(from_commit ? u.commit_ns
                                    : std::chrono::duration_cast<std::chrono::nanoseconds>(
                                          u.event_received.time_since_epoch())
                                          .count());
  if (json) {
    nlohmann::json line{{"version", u.version},        {"from_version", u.from_version},
                        {"initial", u.initial},        {"added", u.added.size()},
                        {"changed", u.changed.size()}, {"removed", u.removed.size()},
                        {"unchanged", u.unchanged},    {"tiles", tiles}};
    if (timed) {
      line["latency_ms"] = latency_ms;
      line["latency_from"] = from_commit ? "commit" : "event";
    }
    std::cout << line.dump() << std::endl;
    return;
  }
  std::cout << absl::StrFormat("version %d  +%d ~%d -%d  (%d unchanged, %d tiles)", u.version,
                               u.added.size(), u.changed.size(), u.removed.size(), u.unchanged,
                               tiles);
  if (u.initial)
    std::cout << (u.from_version > 0 ? absl::StrFormat("  resumed from version %d", u.from_version)
                                     : std::string("  initial"));
  if (timed) {
    std::cout << absl::StrFormat("  %.1f ms from %s", latency_ms, from_commit ? "commit" : "event");
  }
  std::cout << std::endl;
}

// Waits for SIGINT / SIGTERM (blocked in every thread), the replica's end, --count updates or
// --duration; returns the replica's final status.
absl::Status WaitForReplicaEnd(const client::RegionReplica& replica, const sigset_t& signals,
                               const QueryArgs& args, const std::atomic<int64_t>& updates) {
  const auto start = std::chrono::steady_clock::now();
  const timespec poll{0, 200'000'000};
  while (replica.running()) {
    if (sigtimedwait(&signals, nullptr, &poll) > 0) break;
    if (args.count > 0 && updates.load() >= args.count) break;
    const double elapsed_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (args.duration_s > 0.0 && elapsed_s >= args.duration_s) break;
  }
  return replica.final_status();
}

// `watch --replica DIR`: keeps DIR a current replica of the region (client/region_replica.h).
void WatchReplica(const QueryArgs& args) {
  if (args.version != 0 || args.from_latest) {
    Fail(absl::InvalidArgumentError(
             "--replica follows the map from its latest version (or the directory's): no "
             "--version or --latest"),
         kExitBadArguments);
  }
  client::RegionReplicaOptions options;
  options.map_id = args.map_id;
  options.bbox = BoxArg(args);
  options.layers = LayersArg(args);
  options.lod = args.lod;
  options.directory = args.replica_dir;
  // Signals are taken by sigtimedwait below: blocked before gRPC and the replica start threads.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  client::Client client(client::CreateChannel(args.server));
  client::RegionReplica replica(client, options);
  std::atomic<int64_t> updates{0};
  replica.set_on_update([&](const client::ReplicaUpdate& update) {
    PrintReplicaUpdate(update, replica.snapshot().tiles->size(), args.json);
    if (!update.initial) ++updates;
  });
  replica.set_on_error([](const absl::Status& status, std::chrono::milliseconds retry_in) {
    std::cerr << "watch: " << status.message() << " (" << absl::StatusCodeToString(status.code())
              << "); retrying in " << retry_in.count() << " ms" << std::endl;
  });
  if (absl::Status s = replica.Start(); !s.ok()) Fail(s, kExitFailure);
  const absl::Status status = WaitForReplicaEnd(replica, signals, args, updates);
  replica.Stop();
  if (!status.ok()) Fail(status, kExitFailure);
}

void Watch(const QueryArgs& args) {
  CheckMap(args);
  if (!args.replica_dir.empty()) return WatchReplica(args);
  client::Client client(client::CreateChannel(args.server));
  client::WatchQuery query;
  query.map_id = args.map_id;
  query.bbox = BoxArg(args);
  query.layers = LayersArg(args);
  query.from_version = args.version;
  query.start_at_latest = args.from_latest;
  query.duration = std::chrono::milliseconds(static_cast<int64_t>(args.duration_s * 1000.0));
  int64_t seen = 0;
  const absl::Status status = client.WatchMap(query, [&](const client::MapEvent& e) {
    if (args.json) {
      nlohmann::json keys = nlohmann::json::array();
      for (const core::TileKey& key : e.changed) keys.push_back(KeyJson(key));
      std::cout << nlohmann::json{{"map_id", e.map_id},
                                  {"version", e.version},
                                  {"cause", e.cause},
                                  {"created_ns", e.created_ns},
                                  {"changed", keys}}
                       .dump()
                << std::endl;
    } else {
      std::cout << absl::StrFormat("version %d  %s  %s  %d tiles changed\n", e.version,
                                   FormatTimeNs(e.created_ns), e.cause, e.changed.size())
                << std::flush;
    }
    return args.count <= 0 || ++seen < args.count;
  });
  if (!status.ok()) Fail(status, kExitFailure);
}

// --- grid -------------------------------------------------------------------------------------

// ROS map_server conventions (map_saver): occupied 0, free 254, unknown 205; row 0 at the top.
absl::Status WritePgmYaml(const client::OccupancyGrid& grid, const std::string& base) {
  const std::string pgm = base + ".pgm";
  std::ofstream out(pgm, std::ios::binary | std::ios::trunc);
  out << "P5\n# hybridmap " << grid.map_id << " version " << grid.version << "\n"
      << grid.width << " " << grid.height << "\n255\n";
  std::vector<unsigned char> row(grid.width);
  for (int64_t y = static_cast<int64_t>(grid.height) - 1; y >= 0; --y) {
    for (uint32_t x = 0; x < grid.width; ++x) {
      const int8_t cell = grid.cells[static_cast<size_t>(y) * grid.width + x];
      row[x] = cell == 100 ? 0 : cell == 0 ? 254 : 205;
    }
    out.write(reinterpret_cast<const char*>(row.data()), static_cast<std::streamsize>(row.size()));
  }
  if (!out.good()) return absl::UnavailableError(absl::StrCat("cannot write ", pgm));
  YAML::Emitter yaml;
  yaml << YAML::BeginMap;
  yaml << YAML::Key << "image" << YAML::Value << std::filesystem::path(pgm).filename().string();
  yaml << YAML::Key << "mode" << YAML::Value << "trinary";
  yaml << YAML::Key << "resolution" << YAML::Value << grid.resolution_m;
  yaml << YAML::Key << "origin" << YAML::Value << YAML::Flow << YAML::BeginSeq << grid.origin.x()
       << grid.origin.y() << 0.0 << YAML::EndSeq;
  yaml << YAML::Key << "negate" << YAML::Value << 0;
  yaml << YAML::Key << "occupied_thresh" << YAML::Value << 0.65;
  yaml << YAML::Key << "free_thresh" << YAML::Value << 0.25;
  yaml << YAML::EndMap;
  std::ofstream y(base + ".yaml", std::ios::trunc);
  y << yaml.c_str() << "\n";
  if (!y.good()) return absl::UnavailableError(absl::StrCat("cannot write ", base, ".yaml"));
  return absl::OkStatus();
}

// The obstacle band the grid is computed with, and where it came from.
struct Band {
  double min_z = 0.0, max_z = 0.0;  // both 0: every z
  std::string source;               // "given", "floor" or "none"
  double floor_z = 0.0;             // source "floor": the floor plane's height at the box centre
  int64_t version = 0;              // the structure layer's version it was read from (0: none read)
};

// The default band's bottom above the floor: the floor's own points (and its noise) are not
// obstacles.
constexpr double kBandAboveFloorM = 0.1;

// --min-z/--max-z when given; else floor + kBandAboveFloorM .. floor + --robot-height from the
// floor plane with the most inliers of the structure layer at `version`; else every z.
Band ObstacleBand(const QueryArgs& args, client::Client& client, const client::BoundingBox& box) {
  if (args.band_given) return Band{args.min_z, args.max_z, "given"};
  absl::StatusOr<FetchedHybridMap> structure =
      FetchHybridLayers(client, args.map_id, args.version, {core::Layer::kStructure});
  if (!structure.ok()) Fail(structure.status(), kExitFailure);
  const core::StructurePlane* floor = nullptr;
  for (const core::StructurePlane& p : structure->map.planes) {
    if (p.kind == core::PlaneKind::kFloor &&
        (floor == nullptr || p.inliers.size() > floor->inliers.size())) {
      floor = &p;
    }
  }
  if (floor == nullptr || std::abs(floor->coefficients.z()) < 0.5) {
    return Band{0.0, 0.0, "none", 0.0, structure->version};
  }
  const Eigen::Vector3d centre = 0.5 * (box.min + box.max);
  const Eigen::Vector4d& c = floor->coefficients;
  const double floor_z = -(c.x() * centre.x() + c.y() * centre.y() + c.w()) / c.z();
  // (a floor a fraction of a millimetre below 0 is printed as 0.00, not -0.00)
  const double shown_z = std::abs(floor_z) < 5e-3 ? 0.0 : floor_z;
  return Band{floor_z + kBandAboveFloorM, floor_z + args.robot_height_m, "floor", shown_z,
              structure->version};
}

std::string BandText(const Band& band) {
  if (band.source == "floor") {
    return absl::StrFormat(
        "obstacle band z %.2f..%.2f m (floor plane at %.2f m: +%.1f m to + robot height %.1f m)",
        band.min_z, band.max_z, band.floor_z, kBandAboveFloorM, band.max_z - band.floor_z);
  }
  if (band.source == "given") {
    if (band.min_z == 0.0 && band.max_z == 0.0) return "obstacle band: every z (given)";
    return absl::StrFormat("obstacle band z %.2f..%.2f m (given)", band.min_z, band.max_z);
  }
  return "obstacle band: every z (no floor plane in the hybrid layers yet; give --min-z/--max-z)";
}

void PrintGrid(const QueryArgs& args, const client::OccupancyGrid& grid, const Band& band,
               const std::string& base) {
  if (args.json) {
    std::cout << nlohmann::json{{"map_id", grid.map_id},
                                {"version", grid.version},
                                {"width", grid.width},
                                {"height", grid.height},
                                {"resolution_m", grid.resolution_m},
                                {"origin", {grid.origin.x(), grid.origin.y()}},
                                {"occupied", grid.occupied},
                                {"free", grid.free},
                                {"poses", grid.poses},
                                {"lod", grid.lod},
                                {"band",
                                 {{"min_z", band.min_z},
                                  {"max_z", band.max_z},
                                  {"source", band.source},
                                  {"floor_z", band.floor_z}}},
                                {"pgm", base + ".pgm"},
                                {"yaml", base + ".yaml"}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat(
      "grid of map %s at version %d: %d x %d cells of %g m, %d occupied, %d free, %d unknown "
      "(rays from %d poses, lod %d) -> %s.pgm, %s.yaml\n%s\n",
      grid.map_id, grid.version, grid.width, grid.height, grid.resolution_m, grid.occupied,
      grid.free, grid.cells.size() - grid.occupied - grid.free, grid.poses, grid.lod, base, base,
      BandText(band));
}

void Grid(const QueryArgs& args) {
  CheckMap(args);
  std::optional<client::BoundingBox> box = BoxArg(args);
  client::Client client(client::CreateChannel(args.server));
  if (!box.has_value()) {
    absl::StatusOr<client::MapInfo> info = client.GetMapInfo(args.map_id);
    if (!info.ok()) Fail(info.status(), kExitFailure);
    if (info->bounds_empty()) {
      Fail(absl::NotFoundError(absl::StrCat("map ", args.map_id, " has no points; give --bbox")),
           kExitFailure);
    }
    box = client::BoundingBox{info->bounds_min, info->bounds_max};
  }
  const Band band = ObstacleBand(args, client, *box);
  client::GridQuery query;
  query.map_id = args.map_id;
  query.bbox = *box;
  query.resolution_m = args.resolution_m;
  query.min_z = band.min_z;
  query.max_z = band.max_z;
  query.max_range_m = args.max_range_m;
  // The band's version when it came from the floor (latest resolved once, for both reads).
  query.version = band.version != 0 ? band.version : args.version;
  absl::StatusOr<client::OccupancyGrid> grid = client.GetOccupancyGrid(query);
  if (!grid.ok()) Fail(grid.status(), kExitFailure);
  std::string base = args.out;
  for (const char* ext : {".pgm", ".yaml"}) {
    if (base.size() > 5 && base.substr(base.size() - std::string(ext).size()) == ext) {
      base.resize(base.size() - std::string(ext).size());
    }
  }
  if (absl::Status s = WritePgmYaml(*grid, base); !s.ok()) Fail(s, kExitFailure);
  PrintGrid(args, *grid, band, base);
}

void AddCommon(CLI::App* command, QueryArgs* args, bool with_version = true) {
  AddServerOption(*command, &args->server);
  command->add_option("map", args->map_id, "map id")->required();
  if (with_version) {
    command->add_option("--version", args->version, "map version (0: latest)")
        ->check(CLI::NonNegativeNumber)
        ->capture_default_str();
  }
  command->add_option("--bbox", args->bbox, "minx,miny,minz,maxx,maxy,maxz in metres");
  command->add_flag("--json", args->json, "print JSON");
}

}  // namespace

void AddQueryCommands(CLI::App& app) {
  auto args = std::make_shared<QueryArgs>();

  CLI::App* tiles = app.add_subcommand("tiles", "list the tiles of a map at one version");
  AddCommon(tiles, args.get());
  tiles->add_option("--layer", args->layers, "layer (repeat for several; default points)");
  tiles->add_option("--lod", args->lod, "level of detail 0..3")
      ->check(CLI::Range(0, core::kLodCount - 1))
      ->capture_default_str();
  tiles->callback([args] { Tiles(*args); });

  CLI::App* diff = app.add_subcommand("diff", "tiles added, changed, removed between versions");
  AddCommon(diff, args.get());
  diff->add_option("--from", args->from_version, "from this version (0: the empty map)")
      ->check(CLI::NonNegativeNumber);
  diff->add_option("--layer", args->layers, "layer (repeat; default every layer)");
  diff->add_option("--lod", args->diff_lod, "only this LOD (-1: every LOD)")
      ->check(CLI::Range(-1, core::kLodCount - 1));
  diff->callback([args] { Diff(*args); });

  CLI::App* watch = app.add_subcommand(
      "watch", "print one line per committed version touching the region, as they come");
  AddCommon(watch, args.get());
  watch->get_option("--version")->description("events for versions after this one");
  watch->add_flag("--latest", args->from_latest, "only versions committed from now on");
  watch->add_option("--layer", args->layers, "layer (repeat; default every layer)");
  watch->add_option("--count", args->count, "stop after this many events (0: never)");
  watch->add_option("--duration", args->duration_s, "stop after this many seconds (0: never)");
  watch
      ->add_option("--replica", args->replica_dir,
                   "keep DIR a local replica of the region (tile files + manifest.txt; resumes "
                   "from it); one line per update")
      ->type_name("DIR");
  watch->add_option("--lod", args->lod, "with --replica: level of detail 0..3")
      ->check(CLI::Range(0, core::kLodCount - 1))
      ->capture_default_str();
  watch->callback([args] { Watch(*args); });

  CLI::App* grid = app.add_subcommand(
      "grid", "2D occupancy grid of the points layer as ROS map_server PGM + YAML");
  AddCommon(grid, args.get());
  grid->add_option("--resolution", args->resolution_m, "cell edge, metres")->capture_default_str();
  CLI::Option* min_z =
      grid->add_option("--min-z", args->min_z,
                       "obstacle band bottom, metres (default: 0.1 m above the map's floor plane)");
  CLI::Option* max_z = grid->add_option(
      "--max-z", args->max_z,
      "obstacle band top, metres (default: floor + --robot-height; both 0: every z)");
  grid->add_option("--robot-height", args->robot_height_m,
                   "the default band's top above the floor plane, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  grid->add_option("--max-range", args->max_range_m, "ray length for free space (0: 10 m)");
  grid->add_option("--out", args->out, "output base name: writes BASE.pgm and BASE.yaml")
      ->required();
  grid->callback([args, min_z, max_z] {
    args->band_given = min_z->count() + max_z->count() > 0;
    Grid(*args);
  });
}

}  // namespace hybridmap::cli
