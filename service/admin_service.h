// hybridmap.v1.Admin: maps and their bookkeeping. See proto/hybridmap/v1/admin.proto.
#ifndef HYBRIDMAP_SERVICE_ADMIN_SERVICE_H_
#define HYBRIDMAP_SERVICE_ADMIN_SERVICE_H_

#include "engine/service_context.h"
#include "hybridmap/v1/admin.grpc.pb.h"

namespace hybridmap::service {

class AdminService final : public v1::Admin::Service {
 public:
  explicit AdminService(engine::ServiceContext* context) : context_(*context) {}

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

 private:
  engine::ServiceContext& context_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ADMIN_SERVICE_H_
