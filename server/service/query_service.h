// hybridmap.v1.Query: reading the map at a version. See proto/hybridmap/v1/query.proto.
// Every answer is computed at one committed version (resolved once per call) and says which.
#ifndef HYBRIDMAP_SERVER_SERVICE_QUERY_SERVICE_H_
#define HYBRIDMAP_SERVER_SERVICE_QUERY_SERVICE_H_

#include "hybridmap/v1/query.grpc.pb.h"
#include "server/service/service_context.h"

namespace hybridmap::service {

class QueryService final : public v1::Query::Service {
 public:
  explicit QueryService(ServiceContext* context) : context_(*context) {}

  grpc::Status ListTiles(grpc::ServerContext* context, const v1::ListTilesRequest* request,
                         v1::ListTilesResponse* response) override;
  grpc::Status GetTile(grpc::ServerContext* context, const v1::GetTileRequest* request,
                       grpc::ServerWriter<v1::TilePart>* writer) override;
  grpc::Status GetTrajectory(grpc::ServerContext* context, const v1::GetTrajectoryRequest* request,
                             v1::Trajectory* response) override;

 private:
  ServiceContext& context_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVER_SERVICE_QUERY_SERVICE_H_
