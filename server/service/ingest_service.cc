#include "server/service/ingest_service.h"

#include <optional>
#include <string>
#include <utility>

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "server/service/scan_intake.h"
#include "server/service/status.h"

namespace hybridmap::service {
namespace {

const grpc::Status& DrainingStatus() {
  static const grpc::Status kStatus(grpc::StatusCode::UNAVAILABLE,
                                    "server is shutting down; resume from GetSessionState");
  return kStatus;
}

grpc::Status ScanError(const v1::ScanHeader& header, const absl::Status& status) {
  return ToGrpcStatus(absl::Status(
      status.code(), absl::StrCat("scan seq ", header.seq(), " of session \"", header.session_id(),
                                  "\": ", status.message())));
}

}  // namespace

grpc::Status IngestService::StreamScans(
    grpc::ServerContext* context, grpc::ServerReaderWriter<v1::ScanAck, v1::ScanUpload>* stream) {
  ScanAssembler assembler(context_.limits);
  v1::ScanUpload message;
  uint64_t acked = 0;
  uint64_t duplicates = 0;
  while (stream->Read(&message)) {
    if (context_.draining.load()) return DrainingStatus();
    absl::StatusOr<std::optional<AssembledScan>> step = assembler.Add(message);
    if (!step.ok()) {
      spdlog::warn("{}: upload refused: {}", context->peer(), std::string(step.status().message()));
      return ToGrpcStatus(step.status());
    }
    if (!step->has_value()) continue;  // more chunks of this scan to come
    const v1::ScanHeader header = (*step)->header;
    absl::StatusOr<storage::ScanRecord> record = ValidateScan(std::move(**step), context_.limits);
    if (!record.ok()) {
      spdlog::warn("{}: scan refused: {}", context->peer(), std::string(record.status().message()));
      return ScanError(header, record.status());
    }
    absl::StatusOr<storage::InsertResult> stored = context_.writer->InsertScan(*record);
    if (!stored.ok()) {
      spdlog::warn("{}: scan not stored: {}", context->peer(), std::string(stored.status().message()));
      return ScanError(header, stored.status());
    }
    // Committed. After shutdown began it stays unacknowledged; the client resumes and gets a
    // duplicate acknowledgement for it.
    if (context_.draining.load()) return DrainingStatus();
    v1::ScanAck ack;
    ack.set_session_id(header.session_id());
    ack.set_seq(header.seq());
    ack.set_state(v1::SCAN_STATE_RECEIVED);
    ack.set_scan_id(stored->scan_id);
    ack.set_duplicate(stored->duplicate);
    if (!stream->Write(ack)) {
      return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
    }
    ++acked;
    if (stored->duplicate) ++duplicates;
  }
  if (assembler.in_progress()) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "stream ended in the middle of a chunked scan; its chunks do not add up");
  }
  spdlog::info("{}: upload stream closed, {} scans acknowledged ({} duplicates)", context->peer(),
               acked, duplicates);
  return grpc::Status::OK;
}

grpc::Status IngestService::GetSessionState(grpc::ServerContext* /*context*/,
                                            const v1::GetSessionStateRequest* request,
                                            v1::SessionState* response) {
  if (absl::Status s = ValidateName(request->map_id(), "map_id"); !s.ok()) return ToGrpcStatus(s);
  if (absl::Status s = ValidateSessionId(request->session_id(), "session_id"); !s.ok()) {
    return ToGrpcStatus(s);
  }
  if (auto map = context_.reader->GetMap(request->map_id()); !map.ok()) {
    return ToGrpcStatus(map.status());
  }
  response->set_map_id(request->map_id());
  response->set_session_id(request->session_id());
  absl::StatusOr<storage::SessionRecord> session =
      context_.reader->GetSession(request->map_id(), request->session_id());
  if (absl::IsNotFound(session.status())) {
    response->set_exists(false);
    return grpc::Status::OK;
  }
  if (!session.ok()) return ToGrpcStatus(session.status());
  response->set_exists(true);
  response->set_robot_id(session->robot_name);
  response->set_last_seq(session->last_seq);
  response->set_scan_count(session->scan_count);
  return grpc::Status::OK;
}

}  // namespace hybridmap::service
