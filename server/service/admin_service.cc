#include "server/service/admin_service.h"

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "server/service/scan_intake.h"
#include "server/service/status.h"

namespace hybridmap::service {
namespace {

constexpr size_t kMaxDescriptionBytes = 1024;

void SummaryToProto(const storage::MapRecord& map, v1::MapSummary* out) {
  out->set_map_id(map.name);
  out->set_description(map.description);
  out->set_created_ns(map.created_ns);
}

}  // namespace

grpc::Status AdminService::CreateMap(grpc::ServerContext* /*context*/,
                                     const v1::CreateMapRequest* request,
                                     v1::MapSummary* response) {
  if (absl::Status s = ValidateName(request->map_id(), "map_id"); !s.ok()) return ToGrpcStatus(s);
  if (request->description().size() > kMaxDescriptionBytes) {
    return ToGrpcStatus(absl::InvalidArgumentError(absl::StrCat(
        "description is ", request->description().size(), " bytes; at most ", kMaxDescriptionBytes)));
  }
  absl::StatusOr<storage::MapRecord> map =
      context_.writer->CreateMap(request->map_id(), request->description());
  if (!map.ok()) return ToGrpcStatus(map.status());
  spdlog::info("created map \"{}\"", map->name);
  SummaryToProto(*map, response);
  return grpc::Status::OK;
}

grpc::Status AdminService::ListMaps(grpc::ServerContext* /*context*/,
                                    const v1::ListMapsRequest* /*request*/,
                                    v1::ListMapsResponse* response) {
  absl::StatusOr<std::vector<storage::MapRecord>> maps = context_.reader->ListMaps();
  if (!maps.ok()) return ToGrpcStatus(maps.status());
  for (const storage::MapRecord& map : *maps) SummaryToProto(map, response->add_maps());
  return grpc::Status::OK;
}

grpc::Status AdminService::GetMapInfo(grpc::ServerContext* /*context*/,
                                      const v1::GetMapInfoRequest* request,
                                      v1::MapInfo* response) {
  if (absl::Status s = ValidateName(request->map_id(), "map_id"); !s.ok()) return ToGrpcStatus(s);
  absl::StatusOr<storage::MapStats> stats = context_.reader->GetMapStats(request->map_id());
  if (!stats.ok()) return ToGrpcStatus(stats.status());
  SummaryToProto(stats->map, response->mutable_summary());
  response->set_scans(stats->scans);
  response->set_robots(stats->robots);
  response->set_sessions(stats->sessions);
  response->set_bytes(stats->payload_bytes);
  response->set_points(stats->points);
  for (const std::string& robot : stats->robot_names) response->add_robot_ids(robot);
  for (const storage::SessionRecord& s : stats->session_list) {
    v1::SessionInfo* info = response->add_session_infos();
    info->set_session_id(s.session_name);
    info->set_robot_id(s.robot_name);
    info->set_scan_count(s.scan_count);
    info->set_last_seq(s.last_seq);
    info->set_first_stamp_ns(s.first_stamp_ns);
    info->set_last_stamp_ns(s.last_stamp_ns);
  }
  return grpc::Status::OK;
}

}  // namespace hybridmap::service
