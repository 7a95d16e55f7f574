// hybridmap.v1.Admin: maps and their bookkeeping. See proto/hybridmap/v1/admin.proto.
#ifndef HYBRIDMAP_SERVICE_ADMIN_SERVICE_H_
#define HYBRIDMAP_SERVICE_ADMIN_SERVICE_H_

#include <string>
#include <utility>
#include <vector>

#include "engine/service_context.h"
#include "hybridmap/v1/admin.grpc.pb.h"
#include "service/access_control.h"

namespace hybridmap::service {

class AdminService final : public v1::Admin::Service {
 public:
  // Every call passes `access` first (not owned; default: authentication off). Backups go into
  // `backup_dir` (created when absent; empty: Backup is FAILED_PRECONDITION).
  explicit AdminService(engine::ServiceContext* context,
                        const AccessControl* access = &AccessControl::Disabled(),
                        std::string backup_dir = "")
      : context_(*context), access_(*access), backup_dir_(std::move(backup_dir)) {}

  grpc::Status CreateMap(grpc::ServerContext* context, const v1::CreateMapRequest* request,
                         v1::MapSummary* response) override;
  grpc::Status ListMaps(grpc::ServerContext* context, const v1::ListMapsRequest* request,
                        v1::ListMapsResponse* response) override;
  grpc::Status GetMapInfo(grpc::ServerContext* context, const v1::GetMapInfoRequest* request,
                          v1::MapInfo* response) override;
  grpc::Status CompactMap(grpc::ServerContext* context, const v1::CompactMapRequest* request,
                          v1::CompactMapResponse* response) override;
  grpc::Status UploadModel(grpc::ServerContext* context, const v1::UploadModelRequest* request,
                           v1::ModelInfo* response) override;
  grpc::Status ListModels(grpc::ServerContext* context, const v1::ListModelsRequest* request,
                          v1::ListModelsResponse* response) override;
  grpc::Status RebuildHybrid(grpc::ServerContext* context, const v1::RebuildHybridRequest* request,
                             v1::RebuildHybridResponse* response) override;
  grpc::Status Backup(grpc::ServerContext* context, const v1::BackupRequest* request,
                      v1::BackupResponse* response) override;
  grpc::Status DeleteMap(grpc::ServerContext* context, const v1::DeleteMapRequest* request,
                         v1::DeleteMapResponse* response) override;
  grpc::Status ListSessions(grpc::ServerContext* context, const v1::ListSessionsRequest* request,
                            v1::ListSessionsResponse* response) override;
  grpc::Status CheckIntegrity(grpc::ServerContext* context,
                              const v1::CheckIntegrityRequest* request,
                              v1::CheckIntegrityResponse* response) override;

 private:
  // The handlers' bodies, once the call is allowed.
  grpc::Status DoCreateMap(const v1::CreateMapRequest* request, v1::MapSummary* response);
  grpc::Status DoListMaps(const v1::ListMapsRequest* request, v1::ListMapsResponse* response);
  grpc::Status DoGetMapInfo(const v1::GetMapInfoRequest* request, v1::MapInfo* response);
  grpc::Status DoCompactMap(const v1::CompactMapRequest* request, v1::CompactMapResponse* response);
  grpc::Status DoUploadModel(const v1::UploadModelRequest* request, v1::ModelInfo* response);
  grpc::Status DoListModels(const v1::ListModelsRequest* request, v1::ListModelsResponse* response);
  grpc::Status DoRebuildHybrid(const v1::RebuildHybridRequest* request,
                               v1::RebuildHybridResponse* response);

  grpc::Status DoBackup(const v1::BackupRequest* request, v1::BackupResponse* response);
  grpc::Status DoCheckIntegrity(v1::CheckIntegrityResponse* response);
  grpc::Status DoDeleteMap(const v1::DeleteMapRequest* request, v1::DeleteMapResponse* response);
  // Every part of a deletion once MapLifecycle::BeginDelete let it start.
  absl::Status DeleteStarted(const std::string& map, bool force, v1::DeleteMapResponse* response);
  // The sessions of `maps` (in order) after `after` ((map, session); empty: from the start), at
  // most `max` of them; next_page_token set when more follow.
  absl::Status AddSessions(const std::vector<std::string>& maps,
                           const std::pair<std::string, std::string>& after, size_t max,
                           v1::ListSessionsResponse* response);

  engine::ServiceContext& context_;
  const AccessControl& access_;
  const std::string backup_dir_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ADMIN_SERVICE_H_
