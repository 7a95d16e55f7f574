// hybridmap.v1.Ingest: the robot upload path. See proto/hybridmap/v1/ingest.proto for the
// contract and error codes. Each RPC is one small handler: parse, check, delegate, answer.
#ifndef HYBRIDMAP_SERVICE_INGEST_SERVICE_H_
#define HYBRIDMAP_SERVICE_INGEST_SERVICE_H_

#include "engine/service_context.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "service/access_control.h"
#include "service/scan_intake.h"
#include "service/stream_watchdog.h"

namespace hybridmap::service {

class IngestService final : public v1::Ingest::Service {
 public:
  // Every call passes `access` first (not owned; default: authentication off). A stream's
  // token is checked when it opens, and each scan's map and robot id against it as its header
  // arrives (a robot token uploads only as its own robot, into its maps), with the token's scan
  // rate and bytes of the day (AccessControl::AdmitScan) before any of the scan's bytes are read.
  explicit IngestService(engine::ServiceContext* context,
                         const AccessControl* access = &AccessControl::Disabled())
      : context_(*context),
        access_(*access),
        partial_scans_(context->limits.max_partial_scan_bytes),
        watchdog_(std::chrono::milliseconds(context->limits.upload_idle_ms),
                  std::chrono::milliseconds(context->limits.partial_scan_idle_ms)) {}

  // Blocks the calling gRPC thread for the life of the stream. Acks only after the commit.
  grpc::Status StreamScans(grpc::ServerContext* context,
                           grpc::ServerReaderWriter<v1::ScanAck, v1::ScanUpload>* stream) override;
  grpc::Status GetSessionState(grpc::ServerContext* context,
                               const v1::GetSessionStateRequest* request,
                               v1::SessionState* response) override;

 private:
  grpc::Status DoGetSessionState(const v1::GetSessionStateRequest* request,
                                 v1::SessionState* response);

  engine::ServiceContext& context_;
  const AccessControl& access_;
  // The bytes of the scans every stream holds partly received (engine::IngestLimits).
  PartialScanBudget partial_scans_;
  // Ends streams that leave the handler waiting (engine::IngestLimits upload_idle_ms and
  // partial_scan_idle_ms).
  StreamWatchdog watchdog_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_INGEST_SERVICE_H_
