#include "service/admin_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <map>
#include <set>
#include <system_error>
#include <utility>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "engine/hybrid_models.h"
#include "service/answer_pages.h"
#include "service/conversion.h"
#include "service/query_map_info.h"
#include "service/scan_intake.h"
#include "service/status.h"

namespace hybridmap::service {
namespace {

constexpr size_t kMaxDescriptionBytes = 1024;
// Sessions in one ListSessions answer: by default, and at most (admin.proto).
constexpr size_t kDefaultSessions = 1000;
constexpr size_t kMaxSessions = 10'000;
// Ranges of the map settings (admin.proto); 0 in a request means the storage default.
constexpr double kMinTileEdgeM = 1.0;
constexpr double kMaxTileEdgeM = 64.0;
constexpr double kMinVoxelLeafM = 0.005;
constexpr double kMaxVoxelLeafM = 0.5;

// `value` within [min, max] (false for NaN).
absl::Status CheckRange(double value, double min, double max, absl::string_view field) {
  if (value >= min && value <= max) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " ", value, " is out of range ", min, "..", max, " (0: default)"));
}

// The request's settings over the defaults. INVALID_ARGUMENT naming the field.
absl::StatusOr<storage::MapSettings> SettingsFromRequest(const v1::CreateMapRequest& request) {
  storage::MapSettings settings;
  if (!request.registration_method().empty()) {
    if (!storage::IsRegistrationMethod(request.registration_method())) {
      return absl::InvalidArgumentError(
          absl::StrCat("registration_method \"", request.registration_method(), "\" is not one of ",
                       absl::StrJoin(storage::kRegistrationMethods, ", ")));
    }
    settings.registration_method = request.registration_method();
  }
  if (request.tile_edge_m() != 0.0) {
    if (absl::Status s =
            CheckRange(request.tile_edge_m(), kMinTileEdgeM, kMaxTileEdgeM, "tile_edge_m");
        !s.ok()) {
      return s;
    }
    settings.tile_edge_m = request.tile_edge_m();
  }
  if (request.voxel_leaf_m() != 0.0) {
    if (absl::Status s =
            CheckRange(request.voxel_leaf_m(), kMinVoxelLeafM, kMaxVoxelLeafM, "voxel_leaf_m");
        !s.ok()) {
      return s;
    }
    settings.voxel_leaf_m = request.voxel_leaf_m();
  }
  if (request.history_keep_versions() < 0) {
    return absl::InvalidArgumentError(absl::StrCat("history_keep_versions ",
                                                   request.history_keep_versions(),
                                                   " is negative (0 keeps every version)"));
  }
  settings.history_keep_versions = request.history_keep_versions();
  return settings;
}

}  // namespace

grpc::Status AdminService::DoCreateMap(const v1::CreateMapRequest* request,
                                       v1::MapSummary* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  if (request->description().size() > kMaxDescriptionBytes) {
    return ToGrpcStatus(
        absl::InvalidArgumentError(absl::StrCat("description is ", request->description().size(),
                                                " bytes; at most ", kMaxDescriptionBytes)));
  }
  absl::StatusOr<storage::MapSettings> settings = SettingsFromRequest(*request);
  if (!settings.ok()) return ToGrpcStatus(settings.status());
  absl::StatusOr<storage::MapRecord> map =
      context_.writer->CreateMap(request->map_id(), request->description(), *settings);
  if (!map.ok()) return ToGrpcStatus(map.status());
  spdlog::info("created map \"{}\" ({}, tile edge {} m, voxel leaf {} m)", map->name,
               map->settings.registration_method, map->settings.tile_edge_m,
               map->settings.voxel_leaf_m);
  SummaryToProto(*map, response);
  return grpc::Status::OK;
}

grpc::Status AdminService::DoListMaps(const v1::ListMapsRequest* /*request*/,
                                      v1::ListMapsResponse* response) {
  absl::StatusOr<std::vector<storage::MapRecord>> maps = context_.reader->ListMaps();
  if (!maps.ok()) return ToGrpcStatus(maps.status());
  for (const storage::MapRecord& map : *maps) SummaryToProto(map, response->add_maps());
  return grpc::Status::OK;
}

grpc::Status AdminService::DoGetMapInfo(const v1::GetMapInfoRequest* request,
                                        v1::MapInfo* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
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
  response->set_version(stats->latest_version);
  response->set_oldest_version(stats->oldest_version);
  response->set_registered(stats->registered);
  response->set_unregistered(stats->unregistered);
  response->set_pending(stats->pending);
  response->set_registration_method(stats->map.settings.registration_method);
  response->set_tile_edge_m(stats->map.settings.tile_edge_m);
  response->set_voxel_leaf_m(stats->map.settings.voxel_leaf_m);
  response->set_history_keep_versions(stats->map.settings.history_keep_versions);
  if (absl::Status s = FillMapContent(*context_.reader, stats->map.name, response); !s.ok()) {
    return ToGrpcStatus(s);
  }
  absl::StatusOr<storage::HybridState> hybrid = context_.reader->GetHybridState(request->map_id());
  if (!hybrid.ok()) return ToGrpcStatus(hybrid.status());
  response->set_hybrid_version(hybrid->hybrid_version);
  response->set_hybrid_source_version(hybrid->source_version);
  response->set_hybrid_passes(hybrid->passes);
  response->set_hybrid_rebuild_pending(hybrid->rebuild_requested_ns > 0);
  absl::StatusOr<std::vector<storage::ModelRecord>> models =
      context_.reader->ListModels(request->map_id(), /*with_mesh=*/false);
  if (!models.ok()) return ToGrpcStatus(models.status());
  response->set_models(context_.builtin_models.size() + models->size());
  // It lists every robot and session: bounded only by the map's history.
  return ToGrpcStatus(CheckFitsOneMessage(
      *response, absl::StrCat("the info of map \"", stats->map.name, "\""),
      "it lists every session (session_infos); GetSessionState answers one session at a time"));
}

grpc::Status AdminService::DoUploadModel(const v1::UploadModelRequest* request,
                                         v1::ModelInfo* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  absl::StatusOr<storage::ModelRecord> model =
      engine::ModelFromUpload(request->model_id(), request->class_name(), request->mesh_ply());
  if (!model.ok()) return ToGrpcStatus(model.status());
  for (const storage::ModelRecord& builtin : context_.builtin_models) {
    if (builtin.model_id == model->model_id) {
      return ToGrpcStatus(absl::AlreadyExistsError(
          absl::StrCat("model '", model->model_id,
                       "' is a built-in library model and cannot be replaced; pick another id")));
    }
  }
  if (absl::Status s = context_.writer->PutModel(request->map_id(), *model, request->replace());
      !s.ok()) {
    return ToGrpcStatus(s);
  }
  absl::StatusOr<storage::ModelRecord> stored =
      context_.writer->GetModel(request->map_id(), model->model_id);
  if (!stored.ok()) return ToGrpcStatus(stored.status());
  spdlog::info("map \"{}\": model \"{}\" ({}) uploaded, {} triangles, {:.3f} x {:.3f} x {:.3f} m",
               request->map_id(), stored->model_id, stored->class_name, stored->triangles,
               stored->size_m.x(), stored->size_m.y(), stored->size_m.z());
  ModelToProto(*stored, v1::MODEL_SOURCE_UPLOADED, response);
  return grpc::Status::OK;
}

grpc::Status AdminService::DoListModels(const v1::ListModelsRequest* request,
                                        v1::ListModelsResponse* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  absl::StatusOr<std::vector<storage::ModelRecord>> uploaded =
      context_.reader->ListModels(request->map_id(), /*with_mesh=*/false);
  if (!uploaded.ok()) return ToGrpcStatus(uploaded.status());
  std::map<std::string, std::pair<const storage::ModelRecord*, v1::ModelSource>> all;
  for (const auto& m : context_.builtin_models) all[m.model_id] = {&m, v1::MODEL_SOURCE_BUILTIN};
  for (const auto& m : *uploaded) all[m.model_id] = {&m, v1::MODEL_SOURCE_UPLOADED};
  for (const auto& [id, entry] : all)
    ModelToProto(*entry.first, entry.second, response->add_models());
  return grpc::Status::OK;
}

grpc::Status AdminService::DoCompactMap(const v1::CompactMapRequest* request,
                                        v1::CompactMapResponse* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  const bool by_version = request->keep_from_version() != 0;
  const bool by_count = request->keep_last() != 0;
  if (by_version == by_count) {
    return ToGrpcStatus(
        absl::InvalidArgumentError("give exactly one of keep_from_version and keep_last"));
  }
  if (request->keep_from_version() < 0 || request->keep_last() < 0) {
    return ToGrpcStatus(absl::InvalidArgumentError("keep_from_version and keep_last must be >= 1"));
  }
  core::Version keep_from = request->keep_from_version();
  if (by_count) {
    absl::StatusOr<core::Version> latest = context_.writer->LatestVersion(request->map_id());
    if (!latest.ok()) return ToGrpcStatus(latest.status());
    keep_from = std::max<core::Version>(0, *latest - request->keep_last() + 1);
  }
  absl::StatusOr<storage::CompactionResult> result =
      context_.writer->CompactHistory(request->map_id(), keep_from);
  if (!result.ok()) return ToGrpcStatus(result.status());
  spdlog::info("map \"{}\": history compacted, oldest version {} ({} versions, {} tile rows freed)",
               request->map_id(), result->oldest_version, result->versions_deleted,
               result->tile_rows_deleted);
  response->set_oldest_version(result->oldest_version);
  response->set_versions_deleted(result->versions_deleted);
  response->set_tile_rows_deleted(result->tile_rows_deleted);
  return grpc::Status::OK;
}

// Recorded in the store (MapStore::RequestHybridRebuild): the background pass answers it, now or
// after a restart; this daemon may even run with the pass off (another start will do it).
grpc::Status AdminService::DoRebuildHybrid(const v1::RebuildHybridRequest* request,
                                           v1::RebuildHybridResponse* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  absl::StatusOr<core::Version> version = context_.writer->RequestHybridRebuild(request->map_id());
  if (!version.ok()) return ToGrpcStatus(version.status());
  spdlog::info("map \"{}\": full hybrid rebuild requested at version {}", request->map_id(),
               *version);
  response->set_version(*version);
  return grpc::Status::OK;
}

grpc::Status AdminService::DoBackup(const v1::BackupRequest* request,
                                    v1::BackupResponse* response) {
  if (absl::Status s = engine::ValidateName(request->name(), "name"); !s.ok()) {
    return ToGrpcStatus(s);
  }
  if (backup_dir_.empty()) {
    return ToGrpcStatus(absl::FailedPreconditionError("this server has no backup directory"));
  }
  std::error_code error;
  std::filesystem::create_directories(backup_dir_, error);
  if (error) {
    return ToGrpcStatus(absl::InternalError(
        absl::StrCat("cannot make the backup directory ", backup_dir_, ": ", error.message())));
  }
  const std::string path = (std::filesystem::path(backup_dir_) / request->name()).string();
  const auto start = std::chrono::steady_clock::now();
  if (absl::Status s = context_.writer->BackupTo(path); !s.ok()) return ToGrpcStatus(s);
  const auto took = std::chrono::duration_cast<std::chrono::milliseconds>(
      std::chrono::steady_clock::now() - start);
  response->set_path(path);
  response->set_bytes(std::filesystem::file_size(path, error));
  response->set_duration_ms(took.count());
  spdlog::info("backup {}: {} bytes in {} ms", path, response->bytes(), took.count());
  return grpc::Status::OK;
}

grpc::Status AdminService::DoCheckIntegrity(v1::CheckIntegrityResponse* response) {
  const auto start = std::chrono::steady_clock::now();
  absl::StatusOr<std::string> result = context_.reader->IntegrityCheck();
  if (!result.ok()) return ToGrpcStatus(result.status());
  const auto took = std::chrono::duration_cast<std::chrono::milliseconds>(
      std::chrono::steady_clock::now() - start);
  response->set_ok(*result == "ok");
  if (!response->ok()) {
    for (absl::string_view line : absl::StrSplit(*result, '\n')) {
      response->add_problems(std::string(line));
    }
  }
  response->set_duration_ms(took.count());
  spdlog::info("integrity check: {} in {} ms", response->ok() ? "ok" : "PROBLEMS", took.count());
  return grpc::Status::OK;
}

grpc::Status AdminService::DoDeleteMap(const v1::DeleteMapRequest* request,
                                       v1::DeleteMapResponse* response) {
  const std::string& map = request->map_id();
  if (absl::Status s = engine::ValidateName(map, "map_id"); !s.ok()) return ToGrpcStatus(s);
  if (absl::StatusOr<storage::MapRecord> known = context_.writer->GetMap(map); !known.ok()) {
    return ToGrpcStatus(known.status());
  }
  response->set_open_streams(context_.maps.open_streams(map));
  if (absl::Status s = context_.maps.BeginDelete(map, request->force()); !s.ok()) {
    return ToGrpcStatus(s);
  }
  const absl::Status deleted = DeleteStarted(map, request->force(), response);
  context_.maps.EndDelete(map, deleted.ok());
  if (deleted.ok()) {
    spdlog::info("map \"{}\" deleted: {} sessions, {} scans, {} versions, {} tile rows{}", map,
                 response->sessions(), response->scans(), response->versions(),
                 response->tile_rows(), request->force() ? " (forced)" : "");
  }
  return ToGrpcStatus(deleted);
}

// New streams and writes of the map are refused now. Unless forced, scans awaiting
// registration refuse the deletion; then the map's worker stops (its queued scans are not
// registered), the writes under way end, and the store deletes the map in one transaction.
absl::Status AdminService::DeleteStarted(const std::string& map, bool force,
                                         v1::DeleteMapResponse* response) {
  absl::StatusOr<storage::RegistrationCounts> counts = context_.writer->GetRegistrationCounts(map);
  if (!counts.ok()) return counts.status();
  response->set_pending_scans(counts->pending);
  if (counts->pending > 0 && !force) {
    return absl::FailedPreconditionError(
        absl::StrCat("map \"", map, "\" has ", counts->pending,
                     " scans awaiting registration; wait for them (GetMapInfo pending), or force "
                     "the deletion"));
  }
  const absl::Status why = absl::AbortedError(absl::StrCat("map \"", map, "\" is being deleted"));
  if (context_.workers != nullptr) context_.workers->CloseMap(map, why);
  context_.maps.AwaitNoWrites(map);
  absl::StatusOr<storage::MapDeletion> deleted = context_.writer->DeleteMap(map);
  // Deleted or not, the next scan of the map starts a worker afresh (from the store).
  if (context_.workers != nullptr) context_.workers->ReopenMap(map);
  if (!deleted.ok()) return deleted.status();
  response->set_sessions(deleted->sessions);
  response->set_scans(deleted->scans);
  response->set_versions(deleted->versions);
  response->set_tile_rows(deleted->tile_rows);
  response->set_models(deleted->models);
  return absl::OkStatus();
}

absl::Status AdminService::AddSessions(const std::vector<std::string>& maps,
                                       const std::pair<std::string, std::string>& after, size_t max,
                                       v1::ListSessionsResponse* response) {
  for (const std::string& map : maps) {
    if (map < after.first) continue;
    absl::StatusOr<storage::MapStats> stats = context_.reader->GetMapStats(map);
    if (absl::IsNotFound(stats.status())) continue;  // deleted since it was listed
    if (!stats.ok()) return stats.status();
    absl::StatusOr<std::vector<storage::RegistrationRecord>> results =
        context_.reader->GetRegistrations(map, "", storage::kLatestVersion);
    if (!results.ok()) return results.status();
    // session → (registered, unregistered)
    std::map<std::string, std::pair<uint64_t, uint64_t>> done;
    for (const storage::RegistrationRecord& r : *results) {
      if (r.status == storage::RegistrationStatus::kRegistered) ++done[r.session_name].first;
      if (r.status == storage::RegistrationStatus::kUnregistered) ++done[r.session_name].second;
    }
    const std::set<std::string> open = context_.maps.OpenSessions(map);
    for (const storage::SessionRecord& s : stats->session_list) {
      if (map == after.first && s.session_name <= after.second) continue;
      if (static_cast<size_t>(response->sessions_size()) == max) {
        const v1::SessionSummary& last = response->sessions(response->sessions_size() - 1);
        response->set_next_page_token(absl::StrCat(last.map_id(), "/", last.session_id()));
        return absl::OkStatus();
      }
      v1::SessionSummary* out = response->add_sessions();
      out->set_map_id(map);
      out->set_session_id(s.session_name);
      out->set_robot_id(s.robot_name);
      out->set_open(open.count(s.session_name) > 0);
      const auto [registered, unregistered] = done[s.session_name];
      out->set_scans(s.scan_count);
      out->set_registered(registered);
      out->set_unregistered(unregistered);
      out->set_pending(s.scan_count - std::min(s.scan_count, registered + unregistered));
      out->set_last_seq(s.last_seq);
      out->set_first_stamp_ns(s.first_stamp_ns);
      out->set_last_stamp_ns(s.last_stamp_ns);
    }
  }
  return absl::OkStatus();
}

// ---- the gates: MethodRules() decides, before any work ---------------------------------------

grpc::Status AdminService::CreateMap(grpc::ServerContext* context,
                                     const v1::CreateMapRequest* request,
                                     v1::MapSummary* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/CreateMap", request->map_id(),
                      [&] { return DoCreateMap(request, response); });
}

grpc::Status AdminService::ListMaps(grpc::ServerContext* context,
                                    const v1::ListMapsRequest* request,
                                    v1::ListMapsResponse* response) {
  absl::StatusOr<Principal> principal = access_.Check(*context, "/hybridmap.v1.Admin/ListMaps");
  if (!principal.ok()) return ToGrpcStatus(principal.status());
  grpc::Status listed = DoListMaps(request, response);
  if (!listed.ok() || principal->maps.empty()) return listed;
  // A token limited to some maps sees only those.
  v1::ListMapsResponse all;
  all.Swap(response);
  for (const v1::MapSummary& map : all.maps()) {
    if (principal->MayUseMap(map.map_id())) *response->add_maps() = map;
  }
  return listed;
}

grpc::Status AdminService::GetMapInfo(grpc::ServerContext* context,
                                      const v1::GetMapInfoRequest* request, v1::MapInfo* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/GetMapInfo", request->map_id(),
                      [&] { return DoGetMapInfo(request, response); });
}

grpc::Status AdminService::CompactMap(grpc::ServerContext* context,
                                      const v1::CompactMapRequest* request,
                                      v1::CompactMapResponse* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/CompactMap", request->map_id(),
                      [&] { return DoCompactMap(request, response); });
}

grpc::Status AdminService::UploadModel(grpc::ServerContext* context,
                                       const v1::UploadModelRequest* request,
                                       v1::ModelInfo* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/UploadModel", request->map_id(),
                      [&] { return DoUploadModel(request, response); });
}

grpc::Status AdminService::ListModels(grpc::ServerContext* context,
                                      const v1::ListModelsRequest* request,
                                      v1::ListModelsResponse* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/ListModels", request->map_id(),
                      [&] { return DoListModels(request, response); });
}

grpc::Status AdminService::RebuildHybrid(grpc::ServerContext* context,
                                         const v1::RebuildHybridRequest* request,
                                         v1::RebuildHybridResponse* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/RebuildHybrid", request->map_id(),
                      [&] { return DoRebuildHybrid(request, response); });
}

grpc::Status AdminService::Backup(grpc::ServerContext* context, const v1::BackupRequest* request,
                                  v1::BackupResponse* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/Backup", request->name(),
                      [&] { return DoBackup(request, response); });
}

grpc::Status AdminService::CheckIntegrity(grpc::ServerContext* context,
                                          const v1::CheckIntegrityRequest* /*request*/,
                                          v1::CheckIntegrityResponse* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/CheckIntegrity", "",
                      [&] { return DoCheckIntegrity(response); });
}

grpc::Status AdminService::DeleteMap(grpc::ServerContext* context,
                                     const v1::DeleteMapRequest* request,
                                     v1::DeleteMapResponse* response) {
  return access_.Gate(*context, "/hybridmap.v1.Admin/DeleteMap", request->map_id(),
                      [&] { return DoDeleteMap(request, response); });
}

grpc::Status AdminService::ListSessions(grpc::ServerContext* context,
                                        const v1::ListSessionsRequest* request,
                                        v1::ListSessionsResponse* response) {
  constexpr char kMethod[] = "/hybridmap.v1.Admin/ListSessions";
  // One map: its scope checked; every map: the role, then only the token's maps.
  absl::StatusOr<Principal> principal = request->map_id().empty()
                                            ? access_.Admit(*context, kMethod)
                                            : access_.Check(*context, kMethod, request->map_id());
  if (!principal.ok()) return ToGrpcStatus(principal.status());
  const size_t max = request->max_sessions() == 0 ? kDefaultSessions : request->max_sessions();
  if (max > kMaxSessions) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrCat("max_sessions ", max, " is over ", kMaxSessions, "; page with page_token")));
  }
  std::pair<std::string, std::string> after;
  if (!request->page_token().empty()) {
    const size_t slash = request->page_token().find('/');
    if (slash == std::string::npos) {
      return ToGrpcStatus(absl::InvalidArgumentError(
          "page_token is not a next_page_token of ListSessions (map/session)"));
    }
    after = {request->page_token().substr(0, slash), request->page_token().substr(slash + 1)};
  }
  std::vector<std::string> maps;
  if (!request->map_id().empty()) {
    if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok()) {
      return ToGrpcStatus(s);
    }
    absl::StatusOr<storage::MapRecord> map = context_.reader->GetMap(request->map_id());
    if (!map.ok()) return ToGrpcStatus(map.status());
    maps.push_back(map->name);
  } else {
    absl::StatusOr<std::vector<storage::MapRecord>> all = context_.reader->ListMaps();
    if (!all.ok()) return ToGrpcStatus(all.status());
    for (const storage::MapRecord& map : *all) {
      if (principal->MayUseMap(map.name)) maps.push_back(map.name);
    }
  }
  return ToGrpcStatus(AddSessions(maps, after, max, response));
}

}  // namespace hybridmap::service
