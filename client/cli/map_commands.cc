// `hybridmap map create|list|info`.
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/cli/cli_common.h"
#include "client/cli/commands.h"
#include "client/client.h"

namespace hybridmap::cli {
namespace {

struct MapArgs {
  std::string server;
  std::string map_id;
  std::string description;
  bool json = false;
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
  return json;
}

void CreateMap(const MapArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<client::MapSummary> map = client.CreateMap(args.map_id, args.description);
  if (!map.ok()) Fail(map.status(), kExitFailure);
  std::cout << "created map " << map->map_id << "\n";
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
            << absl::StrFormat("sessions     %d\n", info->sessions);
  if (info->session_infos.empty()) return;
  std::cout << absl::StrFormat("  %-32s %-16s %8s %8s  %-24s %s\n", "SESSION", "ROBOT", "SCANS",
                               "LAST_SEQ", "FIRST_STAMP", "LAST_STAMP");
  for (const auto& s : info->session_infos) {
    std::cout << absl::StrFormat("  %-32s %-16s %8d %8d  %-24s %s\n", s.session_id, s.robot_id,
                                 s.scan_count, s.last_seq, FormatTimeNs(s.first_stamp_ns),
                                 FormatTimeNs(s.last_stamp_ns));
  }
}

}  // namespace

void AddMapCommands(CLI::App& app) {
  auto args = std::make_shared<MapArgs>();
  CLI::App* map = app.add_subcommand("map", "create, list and inspect maps");
  map->require_subcommand(1);

  CLI::App* create = map->add_subcommand("create", "create an empty map");
  AddServerOption(*create, &args->server);
  create->add_option("map", args->map_id, "map id: 1..64 of [A-Za-z0-9_.-]")->required();
  create->add_option("--description", args->description, "free text, at most 1024 bytes");
  create->callback([args] { CreateMap(*args); });

  CLI::App* list = map->add_subcommand("list", "list every map, ordered by name");
  AddServerOption(*list, &args->server);
  list->add_flag("--json", args->json, "print JSON");
  list->callback([args] { ListMaps(*args); });

  CLI::App* info = map->add_subcommand("info", "counts and sessions of one map");
  AddServerOption(*info, &args->server);
  info->add_option("map", args->map_id, "map id")->required();
  info->add_flag("--json", args->json, "print JSON");
  info->callback([args] { MapInfo(*args); });
}

}  // namespace hybridmap::cli
