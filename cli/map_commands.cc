// `hybridmap map create|list|info|compact|rebuild-hybrid|export|trajectory`.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "cli/hybrid_commands.h"
#include "client/client.h"
#include "core/draco_codec.h"
#include "core/registration_methods.h"
#include "export/hybrid_export.h"
#include "io/scan_io.h"

namespace hybridmap::cli {
namespace {

struct MapArgs {
  std::string server;
  std::string map_id;
  std::string description;
  bool json = false;
  // create
  std::string method;
  double tile_edge_m = 0.0;
  double voxel_leaf_m = 0.0;
  int64_t keep_versions = 0;
  // compact
  int64_t keep_from_version = 0;
  int64_t keep_last = 0;
  // rebuild-hybrid
  bool wait = false;
  double timeout_s = 600.0;
  // export / trajectory
  std::string format;
  int lod = 0;
  int64_t version = 0;
  std::string bbox;
  std::string out;
  std::string robot_id;
  std::string session_id;
  std::string sensor;              // trajectory: only this sensor kind (empty: all)
  std::string pose = "corrected";  // trajectory: which pose (corrected | odometry | guess)
  // hybrid export
  bool hybrid = false;
  bool draco = false;
  bool clusters = false;
  std::string models_dir;
};

nlohmann::json ToJson(const client::MapSummary& map) {
  return {{"map_id", map.map_id}, {"description", map.description}, {"created_ns", map.created_ns}};
}

nlohmann::json ToJson(const client::MapInfo& info) {
  nlohmann::json sessions = nlohmann::json::array();
  for (const auto& s : info.session_infos) {
    sessions.push_back({{"session_id", s.session_id},
                        {"robot_id", s.robot_id},
                        {"scan_count", s.scan_count},
                        {"last_seq", s.last_seq},
                        {"first_stamp_ns", s.first_stamp_ns},
                        {"last_stamp_ns", s.last_stamp_ns}});
  }
  nlohmann::json json = ToJson(info.summary);
  json["scans"] = info.scans;
  json["robots"] = info.robots;
  json["sessions"] = info.sessions;
  json["bytes"] = info.bytes;
  json["points"] = info.points;
  json["robot_ids"] = info.robot_ids;
  json["sessions_detail"] = sessions;
  json["version"] = info.version;
  json["oldest_version"] = info.oldest_version;
  json["registered"] = info.registered;
  json["unregistered"] = info.unregistered;
  json["pending"] = info.pending;
  json["registration_method"] = info.registration_method;
  json["tile_edge_m"] = info.tile_edge_m;
  json["voxel_leaf_m"] = info.voxel_leaf_m;
  json["hybrid_version"] = info.hybrid_version;
  json["hybrid_source_version"] = info.hybrid_source_version;
  json["hybrid_passes"] = info.hybrid_passes;
  json["hybrid_rebuild_pending"] = info.hybrid_rebuild_pending;
  json["hybrid_current"] = info.hybrid_current();
  json["models"] = info.models;
  return json;
}

void CreateMap(const MapArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  client::Client client(client::CreateChannel(args.server));
  client::MapSettings settings;
  settings.registration_method = args.method;
  settings.tile_edge_m = args.tile_edge_m;
  settings.voxel_leaf_m = args.voxel_leaf_m;
  settings.history_keep_versions = args.keep_versions;
  absl::StatusOr<client::MapSummary> map =
      client.CreateMap(args.map_id, args.description, settings);
  if (!map.ok()) Fail(map.status(), kExitFailure);
  std::cout << "created map " << map->map_id << "\n";
}

void CompactMap(const MapArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  if ((args.keep_from_version > 0) == (args.keep_last > 0)) {
    Fail(absl::InvalidArgumentError("give exactly one of --keep-from and --keep-last"),
         kExitBadArguments);
  }
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<client::CompactionResult> r =
      client.CompactMap(args.map_id, args.keep_from_version, args.keep_last);
  if (!r.ok()) Fail(r.status(), kExitFailure);
  if (args.json) {
    std::cout << nlohmann::json{{"oldest_version", r->oldest_version},
                                {"versions_deleted", r->versions_deleted},
                                {"tile_rows_deleted", r->tile_rows_deleted}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat(
      "map %s: oldest readable version now %d (%d versions folded, %d tile rows freed)\n",
      args.map_id, r->oldest_version, r->versions_deleted, r->tile_rows_deleted);
}

// Admin.RebuildHybrid, and with --wait the polling of GetMapInfo until the pass is done.
void RebuildHybrid(const MapArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<int64_t> requested = client.RebuildHybrid(args.map_id);
  if (!requested.ok()) Fail(requested.status(), kExitFailure);
  if (!args.json) {
    std::cout << absl::StrFormat("map %s: full hybrid rebuild requested at version %d\n",
                                 args.map_id, *requested)
              << std::flush;
  }
  if (!args.wait && !args.json) return;  // the request is recorded; nothing more to print
  absl::StatusOr<client::MapInfo> info = client.GetMapInfo(args.map_id);
  if (args.wait) {
    const auto start = std::chrono::steady_clock::now();
    auto last_report = start;
    while (info.ok() && !info->hybrid_current()) {
      const auto now = std::chrono::steady_clock::now();
      const double waited = std::chrono::duration<double>(now - start).count();
      if (waited > args.timeout_s) {
        Fail(absl::DeadlineExceededError(absl::StrFormat(
                 "the hybrid pass of map %s was not done within %.0f s (it runs in the background "
                 "at low priority; see hybridmapd's log, or wait longer with --timeout)",
                 args.map_id, args.timeout_s)),
             kExitFailure);
      }
      if (now - last_report >= std::chrono::seconds(10)) {
        std::cerr << absl::StrFormat("waiting for the hybrid pass of map %s: %.0f s\n", args.map_id,
                                     waited);
        last_report = now;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
      info = client.GetMapInfo(args.map_id);
    }
  }
  if (!info.ok()) Fail(info.status(), kExitFailure);
  if (args.json) {
    std::cout << nlohmann::json{{"map_id", args.map_id},
                                {"requested_version", *requested},
                                {"version", info->version},
                                {"hybrid_version", info->hybrid_version},
                                {"hybrid_rebuild_pending", info->hybrid_rebuild_pending},
                                {"hybrid_current", info->hybrid_current()}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat("done: hybrid layers current at version %d (%d passes)\n",
                               info->hybrid_version, info->hybrid_passes);
}

void ListMaps(const MapArgs& args) {
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<std::vector<client::MapSummary>> maps = client.ListMaps();
  if (!maps.ok()) Fail(maps.status(), kExitFailure);
  if (args.json) {
    nlohmann::json list = nlohmann::json::array();
    for (const auto& map : *maps) list.push_back(ToJson(map));
    std::cout << nlohmann::json{{"maps", list}}.dump(2) << "\n";
    return;
  }
  if (maps->empty()) {
    std::cout << "no maps\n";
    return;
  }
  std::cout << absl::StrFormat("%-24s %-24s %s\n", "MAP", "CREATED", "DESCRIPTION");
  for (const auto& map : *maps) {
    std::cout << absl::StrFormat("%-24s %-24s %s\n", map.map_id, FormatTimeNs(map.created_ns),
                                 map.description);
  }
}

void MapInfo(const MapArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<client::MapInfo> info = client.GetMapInfo(args.map_id);
  if (!info.ok()) Fail(info.status(), kExitFailure);
  if (args.json) {
    std::cout << ToJson(*info).dump(2) << "\n";
    return;
  }
  std::cout << absl::StrFormat("map          %s\n", info->summary.map_id)
            << absl::StrFormat("description  %s\n", info->summary.description)
            << absl::StrFormat("created      %s\n", FormatTimeNs(info->summary.created_ns))
            << absl::StrFormat("scans        %d\n", info->scans)
            << absl::StrFormat("points       %d\n", info->points)
            << absl::StrFormat("bytes        %s (%d)\n", FormatBytes(info->bytes), info->bytes)
            << absl::StrFormat("robots       %d%s%s\n", info->robots,
                               info->robot_ids.empty() ? "" : ": ",
                               absl::StrJoin(info->robot_ids, ", "))
            << absl::StrFormat("sessions     %d\n", info->sessions)
            << absl::StrFormat("version      %d (oldest kept %d)\n", info->version,
                               info->oldest_version)
            << absl::StrFormat("registered   %d\n", info->registered)
            << absl::StrFormat("unregistered %d\n", info->unregistered)
            << absl::StrFormat("pending      %d\n", info->pending)
            << absl::StrFormat("method       %s\n", info->registration_method)
            << absl::StrFormat("tile edge    %g m\n", info->tile_edge_m)
            << absl::StrFormat("voxel leaf   %g m\n", info->voxel_leaf_m)
            << absl::StrFormat("hybrid       version %d%s (%d passes, from points of version %d)\n",
                               info->hybrid_version,
                               info->hybrid_current()         ? " = latest"
                               : info->hybrid_rebuild_pending ? ", full rebuild pending"
                                                              : "",
                               info->hybrid_passes, info->hybrid_source_version)
            << absl::StrFormat("models       %d\n", info->models);
  if (info->session_infos.empty()) return;
  std::cout << absl::StrFormat("  %-32s %-16s %8s %8s  %-24s %s\n", "SESSION", "ROBOT", "SCANS",
                               "LAST_SEQ", "FIRST_STAMP", "LAST_STAMP");
  for (const auto& s : info->session_infos) {
    std::cout << absl::StrFormat("  %-32s %-16s %8d %8d  %-24s %s\n", s.session_id, s.robot_id,
                                 s.scan_count, s.last_seq, FormatTimeNs(s.first_stamp_ns),
                                 FormatTimeNs(s.last_stamp_ns));
  }
}

bool Inside(const Eigen::Vector3f& p, const client::BoundingBox& box) {
  const Eigen::Vector3d q = p.cast<double>();
  return (q.array() >= box.min.array()).all() && (q.array() <= box.max.array()).all();
}

// Appends the decoded points of every part of `tile` (cropped to `box` when given).
absl::Status AppendTile(const client::Tile& tile, const std::optional<client::BoundingBox>& box,
                        core::PointCloud* cloud, bool* all_have_intensity) {
  for (size_t i = 0; i < tile.parts.size(); ++i) {
    const client::TilePartData& part = tile.parts[i];
    if (part.codec != core::kDracoCodecName) {
      return absl::UnimplementedError(absl::StrCat("tile ", tile.key.ToString(), " part ", i,
                                                   ": codec \"", part.codec, "\" is not draco"));
    }
    absl::StatusOr<core::PointCloud> decoded =
        core::DecodeDraco(part.data, core::DracoDecodeLimits{});
    if (!decoded.ok()) {
      return absl::Status(decoded.status().code(),
                          absl::StrCat("tile ", tile.key.ToString(), " part ", i, ": ",
                                       decoded.status().message()));
    }
    if (!decoded->has_intensity()) *all_have_intensity = false;
    for (size_t k = 0; k < decoded->size(); ++k) {
      if (box.has_value() && !Inside(decoded->points[k], *box)) continue;
      cloud->points.push_back(decoded->points[k]);
      cloud->intensity.push_back(decoded->has_intensity() ? decoded->intensity[k] : 0.0f);
    }
  }
  return absl::OkStatus();
}

// The hybrid map (structure, objects, meshes) at a version, in one of the export formats.
void ExportHybrid(const MapArgs& args, exports::ExportFormat format) {
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<FetchedHybridMap> fetched =
      FetchHybridMap(client, args.map_id, args.version, args.clusters);
  if (!fetched.ok()) Fail(fetched.status(), kExitFailure);
  const core::HybridMap& map = fetched->map;
  if (map.planes.empty() && map.objects.empty() && map.meshes.empty()) {
    Fail(absl::NotFoundError(absl::StrCat("map ", args.map_id, " has no hybrid layers at version ",
                                          fetched->version,
                                          " (has the hybrid pass run? see map info)")),
         kExitFailure);
  }
  std::set<std::string> ids;
  for (const auto& o : map.objects) ids.insert(o.model_id);
  // Models the directory has; objects of other (uploaded) models are written as their box.
  exports::ModelLibrary library;
  for (const std::string& id : ids) {
    absl::StatusOr<exports::ModelLibrary> one = exports::LoadModelLibrary(
        args.models_dir.empty() ? DefaultModelsDir() : args.models_dir, {id});
    if (one.ok()) library.merge(*one);
  }
  exports::ExportOptions options;
  options.map_name = args.map_id;
  options.version = fetched->version;
  options.gltf_draco = args.draco;
  options.include_clusters = args.clusters;
  absl::StatusOr<exports::ExportResult> result =
      exports::ExportHybridMap(map, library, format, args.out, options);
  if (!result.ok()) Fail(result.status(), kExitFailure);
  for (const std::string& id : result->objects_without_model) {
    std::cerr << "warning: object " << id << ": model not found in the models directory, "
              << "written as its bounding box\n";
  }
  std::cout << absl::StrFormat(
      "exported the hybrid map of %s at version %d (%d planes, %d objects, %d meshes) as %s: "
      "%d files, %s, main file %s\n",
      args.map_id, fetched->version, map.planes.size(), map.objects.size(), map.meshes.size(),
      exports::ExportFormatName(format), result->files.size(), FormatBytes(result->total_bytes),
      args.out);
}

// The format of `map export`: --format, else from the output's extension (.wrl: vrml, .glb:
// gltf); *extension is that extension without its dot. Ends the command on an unknown one.
std::string ExportFormatOf(const MapArgs& args, exports::ExportFormat* hybrid_format,
                           std::string* extension) {
  *extension = absl::AsciiStrToLower(std::filesystem::path(args.out).extension().string());
  if (!extension->empty()) extension->erase(0, 1);
  if (*extension == "wrl") *extension = "vrml";
  if (*extension == "glb") *extension = "gltf";
  const std::string format = args.format.empty() ? *extension : args.format;
  if (!exports::ParseExportFormat(format, hybrid_format)) {
    Fail(absl::InvalidArgumentError(
             absl::StrCat(args.out,
                          ": give --format vrml|gltf|ply|pcd|xml or an output ending in "
                          ".wrl/.glb/.ply/.pcd/.xml")),
         kExitBadArguments);
  }
  return format;
}

// The registered points of one LOD at one version (inside --bbox) as a .pcd or .ply file.
void ExportPoints(const MapArgs& args) {
  std::optional<client::BoundingBox> box;
  if (!args.bbox.empty()) {
    absl::StatusOr<client::BoundingBox> parsed = ParseBox(args.bbox);
    if (!parsed.ok()) Fail(parsed.status(), kExitBadArguments);
    box = *parsed;
  }

  client::Client client(client::CreateChannel(args.server));
  client::TileQuery query;
  query.map_id = args.map_id;
  query.bbox = box;
  query.layer = core::Layer::kPoints;
  query.lod = args.lod;
  query.version = args.version;
  absl::StatusOr<client::TileList> list = client.ListTiles(query);
  if (!list.ok()) Fail(list.status(), kExitFailure);
  core::PointCloud cloud;
  bool all_have_intensity = true;
  for (const client::TileInfo& info : list->tiles) {
    // Every tile at the version the list was answered at: one consistent map.
    absl::StatusOr<client::Tile> tile = client.GetTile(args.map_id, info.key, list->version);
    if (!tile.ok()) Fail(tile.status(), kExitFailure);
    if (absl::Status s = AppendTile(*tile, box, &cloud, &all_have_intensity); !s.ok()) {
      Fail(s, kExitFailure);
    }
  }
  if (!all_have_intensity) cloud.intensity.clear();
  if (cloud.empty()) {
    Fail(absl::NotFoundError(absl::StrCat("map ", args.map_id, " has no points at version ",
                                          list->version, " (layer points, lod ", args.lod,
                                          box.has_value() ? ", in the box" : "",
                                          "); nothing written")),
         kExitFailure);
  }
  if (absl::Status s = io::WriteScanFile(args.out, cloud); !s.ok()) Fail(s, kExitFailure);
  std::cout << absl::StrFormat(
      "exported %d points from %d tiles of map %s at version %d "
      "(lod %d) to %s\n",
      cloud.size(), list->tiles.size(), args.map_id, list->version, args.lod, args.out);
}

void ExportMap(const MapArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  exports::ExportFormat hybrid_format;
  std::string extension;
  const std::string format = ExportFormatOf(args, &hybrid_format, &extension);
  // pcd and ply are the registered points unless --hybrid; the others are always the hybrid map.
  if (args.hybrid || (format != "pcd" && format != "ply")) {
    if (args.lod != 0 || !args.bbox.empty()) {
      Fail(absl::InvalidArgumentError("--lod and --bbox apply to the points export only"),
           kExitBadArguments);
    }
    ExportHybrid(args, hybrid_format);
    return;
  }
  if (extension != format) {
    Fail(absl::InvalidArgumentError(absl::StrCat(args.out, ": the output file must end in .",
                                                 format, " for --format ", format)),
         kExitBadArguments);
  }
  ExportPoints(args);
}

void PrintTrajectory(const MapArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  if (!args.robot_id.empty()) {
    if (absl::Status s = CheckId("robot id", args.robot_id, false); !s.ok()) {
      Fail(s, kExitBadArguments);
    }
  }
  if (!args.session_id.empty()) {
    if (absl::Status s = CheckId("session id", args.session_id, true); !s.ok()) {
      Fail(s, kExitBadArguments);
    }
  }
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<client::Trajectory> trajectory =
      client.GetTrajectory({args.map_id, args.session_id, args.robot_id, args.version});
  if (!trajectory.ok()) Fail(trajectory.status(), kExitFailure);
  size_t counts[4] = {0, 0, 0, 0};
  nlohmann::json poses = nlohmann::json::array();
  for (const client::TrajectoryPose& pose : trajectory->poses) {
    if (!args.sensor.empty() && pose.sensor_kind != SensorNames().at(args.sensor)) continue;
    if (args.json) {
      const auto t = [](const core::Pose& p) {
        return nlohmann::json{p.translation.x(), p.translation.y(), p.translation.z()};
      };
      const auto q = [](const core::Pose& p) {
        return nlohmann::json{p.rotation.x(), p.rotation.y(), p.rotation.z(), p.rotation.w()};
      };
      poses.push_back({{"session", pose.session_id},
                       {"robot", pose.robot_id},
                       {"seq", pose.seq},
                       {"stamp_ns", pose.stamp_ns},
                       {"state", client::ScanStateName(pose.state)},
                       {"version", pose.version},
                       {"t", t(pose.pose)},
                       {"q", q(pose.pose)},
                       {"odom", {{"t", t(pose.odom_pose)}, {"q", q(pose.odom_pose)}}},
                       {"guess", {{"t", t(pose.guess_pose)}, {"q", q(pose.guess_pose)}}}});
    } else {
      const core::Pose& p = args.pose == "odometry" ? pose.odom_pose
                            : args.pose == "guess"  ? pose.guess_pose
                                                    : pose.pose;
      std::cout << io::FormatTumLine(io::StampedPose{pose.stamp_ns, p}) << "\n";
    }
    ++counts[static_cast<int>(pose.state)];
  }
  if (args.json) {
    std::cout << nlohmann::json{{"map", trajectory->map_id},
                                {"version", trajectory->version},
                                {"poses", poses}}
                     .dump(2)
              << "\n";
  }
  std::cerr << absl::StrFormat(
      "map %s at version %d: %d poses%s (%d registered, %d unregistered, %d pending)\n",
      trajectory->map_id, trajectory->version, counts[0] + counts[1] + counts[2] + counts[3],
      args.sensor.empty() ? std::string() : absl::StrCat(" of sensor ", args.sensor),
      counts[static_cast<int>(client::ScanState::kRegistered)],
      counts[static_cast<int>(client::ScanState::kUnregistered)],
      counts[static_cast<int>(client::ScanState::kReceived)]);
}

// `map create` accepts these settings (help texts name the same bounds and defaults).
constexpr double kMinTileEdgeM = 1.0;
constexpr double kMaxTileEdgeM = 64.0;
constexpr double kMinVoxelLeafM = 0.005;
constexpr double kMaxVoxelLeafM = 0.5;

void AddCreateCommand(CLI::App& map, const std::shared_ptr<MapArgs>& args) {
  CLI::App* create = map.add_subcommand("create", "create an empty map");
  AddServerOption(*create, &args->server);
  create->add_option("map", args->map_id, "map id: 1..64 of [A-Za-z0-9_.-]")->required();
  create->add_option("--description", args->description, "free text, at most 1024 bytes");
  create->add_option("--method", args->method, "registration method (default: ndt)")
      ->check(CLI::IsMember(std::vector<std::string>(std::begin(core::kRegistrationMethodNames),
                                                     std::end(core::kRegistrationMethodNames))));
  create->add_option("--tile-edge", args->tile_edge_m, "tile cube edge, metres, 1..64 (default 8)")
      ->check(CLI::Range(kMinTileEdgeM, kMaxTileEdgeM));
  create
      ->add_option("--voxel-leaf", args->voxel_leaf_m,
                   "LOD 0 voxel leaf, metres, 0.005..0.5 (default 0.02)")
      ->check(CLI::Range(kMinVoxelLeafM, kMaxVoxelLeafM));
  create
      ->add_option("--keep-versions", args->keep_versions,
                   "history kept: the last N versions (default 0: every version)")
      ->check(CLI::NonNegativeNumber);
  create->callback([args] { CreateMap(*args); });
}

// `map compact` and `map rebuild-hybrid`: the commands that change a map's history or layers.
void AddMaintenanceCommands(CLI::App& map, const std::shared_ptr<MapArgs>& args) {
  CLI::App* compact = map.add_subcommand(
      "compact", "fold old versions; reads below the new oldest version fail afterwards");
  AddServerOption(*compact, &args->server);
  compact->add_option("map", args->map_id, "map id")->required();
  compact->add_option("--keep-from", args->keep_from_version, "keep this version and later")
      ->check(CLI::PositiveNumber);
  compact->add_option("--keep-last", args->keep_last, "keep the last N versions")
      ->check(CLI::PositiveNumber);
  compact->add_flag("--json", args->json, "print JSON");
  compact->callback([args] { CompactMap(*args); });

  CLI::App* rebuild = map.add_subcommand(
      "rebuild-hybrid",
      "recompute the hybrid layers of the latest version by one full pass (after a library "
      "change, or for a result that does not depend on how scans fell into incremental passes)");
  AddServerOption(*rebuild, &args->server);
  rebuild->add_option("map", args->map_id, "map id")->required();
  rebuild->add_flag("--wait", args->wait, "return when the pass is done (progress on stderr)");
  rebuild->add_option("--timeout", args->timeout_s, "with --wait: give up after S seconds")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  rebuild->add_flag("--json", args->json, "print JSON");
  rebuild->callback([args] { RebuildHybrid(*args); });
}

void AddListAndInfoCommands(CLI::App& map, const std::shared_ptr<MapArgs>& args) {
  CLI::App* list = map.add_subcommand("list", "list every map, ordered by name");
  AddServerOption(*list, &args->server);
  list->add_flag("--json", args->json, "print JSON");
  list->callback([args] { ListMaps(*args); });

  CLI::App* info = map.add_subcommand("info", "counts and sessions of one map");
  AddServerOption(*info, &args->server);
  info->add_option("map", args->map_id, "map id")->required();
  info->add_flag("--json", args->json, "print JSON");
  info->callback([args] { MapInfo(*args); });
}

void AddExportCommand(CLI::App& map, const std::shared_ptr<MapArgs>& args) {
  CLI::App* exp = map.add_subcommand(
      "export",
      "write the hybrid map (vrml, gltf, xml; ply/pcd with --hybrid) or the registered points "
      "(ply, pcd) at one version (docs/export.md)");
  AddServerOption(*exp, &args->server);
  exp->add_option("map", args->map_id, "map id")->required();
  exp->add_option("--format", args->format,
                  "vrml|gltf|ply|pcd|xml (default: from OUT's extension .wrl .glb .ply .pcd .xml)")
      ->check(CLI::IsMember(std::vector<std::string>(std::begin(exports::kExportFormatNames),
                                                     std::end(exports::kExportFormatNames))));
  exp->add_flag("--hybrid", args->hybrid, "ply/pcd: the hybrid map instead of the points");
  exp->add_flag("--draco", args->draco, "gltf: KHR_draco_mesh_compression for the meshes");
  exp->add_flag("--clusters", args->clusters, "also write the clusters layer as points");
  exp->add_option("--models", args->models_dir,
                  "library models directory (default: $HYBRIDMAP_MODELS, else ./models)");
  exp->add_option("--lod", args->lod, "level of detail, 0 (finest) .. 3")
      ->check(CLI::Range(0, core::kLodCount - 1))
      ->capture_default_str();
  exp->add_option("--version", args->version, "map version (0: latest)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  exp->add_option("--bbox", args->bbox,
                  "minx,miny,minz,maxx,maxy,maxz in metres: tiles touching it, points inside it");
  exp->add_option("out", args->out, "output file (.wrl .glb .ply .pcd .xml)")->required();
  exp->callback([args] { ExportMap(*args); });
}

void AddTrajectoryCommand(CLI::App& map, const std::shared_ptr<MapArgs>& args) {
  CLI::App* trajectory = map.add_subcommand(
      "trajectory",
      "print poses map<-base in TUM format, one line per scan: corrected, or with --pose the "
      "uploaded odometry (the baseline of `eval ate`) or the re-anchored guess (planar-laser "
      "scans included: --sensor selects one kind)");
  AddServerOption(*trajectory, &args->server);
  trajectory->add_option("map", args->map_id, "map id")->required();
  trajectory->add_option("--robot", args->robot_id, "only this robot");
  trajectory->add_option("--session", args->session_id, "only this session");
  trajectory
      ->add_option("--sensor", args->sensor,
                   "only the scans of this sensor kind (a session with a planar laser has a laser "
                   "pose and a 3D scan's pose per time stamp; e.g. --sensor sr4000)")
      ->check(CLI::IsMember(SensorNameList()));
  trajectory->add_option("--version", args->version, "map version (0: latest)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  trajectory
      ->add_option("--pose", args->pose,
                   "which pose to print: corrected (after registration), odometry (as uploaded) "
                   "or guess (odometry re-anchored on the robot's earlier corrections)")
      ->check(CLI::IsMember({"corrected", "odometry", "guess"}))
      ->capture_default_str();
  trajectory->add_flag("--json", args->json,
                       "print JSON: per scan its session, robot, seq, stamp, state "
                       "(registered | unregistered | received), version, pose (t, q xyzw), odom "
                       "and guess ({t, q})");
  trajectory->callback([args] { PrintTrajectory(*args); });
}

}  // namespace

void AddMapCommands(CLI::App& app) {
  auto args = std::make_shared<MapArgs>();
  CLI::App* map = app.add_subcommand("map", "create, list and inspect maps");
  map->require_subcommand(1);
  AddCreateCommand(*map, args);
  AddMaintenanceCommands(*map, args);
  AddListAndInfoCommands(*map, args);
  AddExportCommand(*map, args);
  AddTrajectoryCommand(*map, args);
  AddMapStatsCommand(*map);
}

}  // namespace hybridmap::cli
