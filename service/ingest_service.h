// hybridmap.v1.Ingest: the robot upload path. See proto/hybridmap/v1/ingest.proto for the
// contract and error codes. Each RPC is one small handler: parse, check, delegate, answer.
#ifndef HYBRIDMAP_SERVICE_INGEST_SERVICE_H_
#define HYBRIDMAP_SERVICE_INGEST_SERVICE_H_

#include "engine/service_context.h"
#include "hybridmap/v1/ingest.grpc.pb.h"

namespace hybridmap::service {

class IngestService final : public v1::Ingest::Service {
 public:
  explicit IngestService(engine::ServiceContext* context) : context_(*context) {}

  // Blocks the calling gRPC thread for the life of the stream. Acks only after the commit.
  grpc::Status StreamScans(grpc::ServerContext* context,
                           grpc::ServerReaderWriter<v1::ScanAck, v1::ScanUpload>* stream) override;
  grpc::Status GetSessionState(grpc::ServerContext* context,
                               const v1::GetSessionStateRequest* request,
                               v1::SessionState* response) override;

 private:
  engine::ServiceContext& context_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_INGEST_SERVICE_H_
