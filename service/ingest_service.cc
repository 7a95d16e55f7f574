#include "service/ingest_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "engine/registration_queue.h"
#include "proto/wire.h"
#include "service/ack_stream.h"
#include "service/conversion.h"
#include "service/scan_intake.h"
#include "service/status.h"

namespace hybridmap::service {
namespace {

constexpr char kStreamScansMethod[] = "/hybridmap.v1.Ingest/StreamScans";

const grpc::Status& DrainingStatus() {
  static const grpc::Status kStatus(grpc::StatusCode::UNAVAILABLE,
                                    "server is shutting down; resume from GetSessionState");
  return kStatus;
}

grpc::Status ScanError(const v1::ScanHeader& header, const absl::Status& status) {
  return ToGrpcStatus(
      absl::Status(status.code(), absl::StrCat("scan seq ", header.seq(), " of session \"",
                                               header.session_id(), "\": ", status.message())));
}

// Checks an assembled scan against its header and stores it as a scan of `owner` (the session's
// owner when it opens one: the token id with authentication on, else empty); the error (logged)
// ends the stream.
grpc::Status StoreScan(engine::ServiceContext& service, grpc::ServerContext* context,
                       const v1::ScanHeader& header, AssembledScan assembled,
                       const std::string& owner, ValidatedScan* scan,
                       storage::InsertResult* stored) {
  absl::StatusOr<ValidatedScan> validated = ValidateScan(std::move(assembled), service.limits);
  if (!validated.ok()) {
    spdlog::warn("{}: scan refused: {}", context->peer(),
                 std::string(validated.status().message()));
    return ScanError(header, validated.status());
  }
  *scan = *std::move(validated);
  scan->record.session_owner = owner;
  absl::StatusOr<storage::InsertResult> inserted = service.writer->InsertScan(scan->record);
  if (!inserted.ok()) {
    spdlog::warn("{}: scan not stored: {}", context->peer(),
                 std::string(inserted.status().message()));
    return ScanError(header, inserted.status());
  }
  *stored = *inserted;
  return grpc::Status::OK;
}

v1::ScanAck ReceivedAck(const v1::ScanHeader& header, const storage::InsertResult& stored) {
  v1::ScanAck ack;
  ack.set_session_id(header.session_id());
  ack.set_seq(header.seq());
  ack.set_state(v1::SCAN_STATE_RECEIVED);
  ack.set_scan_id(stored.scan_id);
  ack.set_duplicate(stored.duplicate);
  return ack;
}

// The registration job of a newly stored scan; its cloud is moved out of `scan`.
engine::RegistrationJob RegistrationJobFor(int64_t scan_id, ValidatedScan* scan) {
  engine::RegistrationJob job;
  job.scan_id = scan_id;
  job.map_name = scan->record.map_name;
  job.session = scan->record.session_name;
  job.robot = scan->record.robot_name;
  job.seq = scan->record.seq;
  job.stamp_ns = scan->record.stamp_ns;
  job.sensor_kind = scan->record.sensor_kind;
  job.cloud = std::move(scan->cloud);
  job.odom_pose = scan->record.odom_pose;
  job.extrinsic = scan->record.extrinsic;
  job.own_odom_frame = scan->record.own_odom_frame;
  return job;
}

// Hands `job` to its map's worker; the registration ack goes to `acks` when it is done. Blocks
// while the map's queue is full: the stream is not read meanwhile (flow control). The error of
// Enqueue when the job was not taken (UNAVAILABLE: shutting down).
absl::Status EnqueueRegistration(engine::ServiceContext& context,
                                 const std::shared_ptr<AckStream>& acks,
                                 engine::RegistrationJob job) {
  acks->ExpectRegistration();
  // Registration is the writer too: the query lane yields until the job is gone (done, or
  // dropped unrun at shutdown: the count goes down when the last copy of on_done is destroyed).
  engine::WriterActivity* activity = &context.writer_activity;
  activity->Begin();
  std::shared_ptr<void> outstanding(nullptr, [activity](void*) { activity->End(); });
  job.on_done = [acks, outstanding](const engine::RegistrationOutcome& outcome) {
    if (outcome.status.ok()) acks->Push(RegistrationAck(outcome));
    acks->RegistrationDone();
  };
  outstanding.reset();
  absl::Status s = context.workers->Enqueue(std::move(job));
  if (!s.ok()) acks->RegistrationDone();
  return s;
}

// The maps and sessions one stream uploads to, opened in engine::MapLifecycle with the stream's
// first scan header for each and closed when the stream ends: a deletion of such a map refuses
// unless forced, and the stream finds it deleted at its next scan or at its end.
class StreamMaps {
 public:
  explicit StreamMaps(engine::MapLifecycle* lifecycle) : lifecycle_(*lifecycle) {}
  ~StreamMaps() {
    for (const auto& [map, session] : sessions_) lifecycle_.CloseSession(map, session);
    for (const auto& [map, generation] : generations_) lifecycle_.Close(map);
  }
  StreamMaps(const StreamMaps&) = delete;
  StreamMaps& operator=(const StreamMaps&) = delete;

  // A scan header for (map, session): ABORTED while the map is being deleted, NOT_FOUND once it
  // was deleted since this stream opened it.
  absl::Status Use(const std::string& map, const std::string& session) {
    auto known = generations_.find(map);
    if (known == generations_.end()) {
      absl::StatusOr<uint64_t> generation = lifecycle_.Open(map);
      if (!generation.ok()) return generation.status();
      known = generations_.emplace(map, *generation).first;
    } else if (absl::Status s = lifecycle_.CheckNotDeleted(map, known->second); !s.ok()) {
      return s;
    }
    if (sessions_.emplace(map, session).second) lifecycle_.OpenSession(map, session);
    return absl::OkStatus();
  }
  // Storing a scan of `map` (opened by Use) and handing it over: a deletion waits for it.
  absl::Status BeginWrite(const std::string& map) {
    auto known = generations_.find(map);
    if (known == generations_.end()) return absl::InternalError("a scan of a map never opened");
    return lifecycle_.BeginWrite(map, known->second);
  }
  void EndWrite(const std::string& map) { lifecycle_.EndWrite(map); }
  // NOT_FOUND when a map of this stream was deleted since it opened it.
  absl::Status CheckNoneDeleted() const {
    for (const auto& [map, generation] : generations_) {
      if (absl::Status s = lifecycle_.CheckNotDeleted(map, generation); !s.ok()) return s;
    }
    return absl::OkStatus();
  }

 private:
  engine::MapLifecycle& lifecycle_;
  std::map<std::string, uint64_t> generations_;
  std::set<std::pair<std::string, std::string>> sessions_;
};

// The quota charge of the scan being received (AccessControl::AdmitScan), given back unless the
// scan is newly stored: a scan refused later, a duplicate, or one whose stream ends first.
class PendingCharge {
 public:
  PendingCharge(const AccessControl& access, const Principal& principal)
      : access_(access), principal_(principal) {}
  ~PendingCharge() { GiveBack(); }
  PendingCharge(const PendingCharge&) = delete;
  PendingCharge& operator=(const PendingCharge&) = delete;

  void Hold(const ScanCharge& charge) {
    GiveBack();
    charge_ = charge;
  }
  void Keep() { charge_ = ScanCharge{}; }
  void GiveBack() {
    if (charge_.bytes > 0) access_.ReturnScanCharge(principal_, charge_);
    charge_ = ScanCharge{};
  }

 private:
  const AccessControl& access_;
  const Principal& principal_;
  ScanCharge charge_;
};

// A scan's first chunk: whose and where, before its bytes. The token's scope, the map opened for
// the stream, and the token's ingest quotas (a refusal by quota carries its retry hint); the
// charge goes to `charge`.
grpc::Status AdmitScanHeader(const AccessControl& access, grpc::ServerContext* context,
                             const Principal& principal, const v1::ScanHeader& header,
                             StreamMaps* maps, PendingCharge* charge) {
  if (absl::Status s = access.CheckScope(*context, principal, kStreamScansMethod, header.map_id(),
                                         header.robot_id());
      !s.ok()) {
    return ToGrpcStatus(s);
  }
  if (absl::Status s = maps->Use(header.map_id(), header.session_id()); !s.ok()) {
    return ToGrpcStatus(s);
  }
  int64_t retry_after_ms = 0;
  const auto bytes = static_cast<int64_t>(
      std::min<uint64_t>(header.payload_bytes(), std::numeric_limits<int64_t>::max()));
  absl::StatusOr<ScanCharge> admitted = access.AdmitScan(
      *context, principal, kStreamScansMethod,
      absl::StrCat(header.map_id(), "/", header.robot_id()), bytes, &retry_after_ms);
  if (!admitted.ok()) {
    if (retry_after_ms > 0) {
      context->AddTrailingMetadata(wire::kRetryAfterMsKey, std::to_string(retry_after_ms));
    }
    return ScanError(header, admitted.status());
  }
  charge->Hold(*admitted);
  return grpc::Status::OK;
}

// What one stream stored.
struct StreamTally {
  uint64_t acked = 0;
  uint64_t duplicates = 0;
  uint64_t stored_new = 0;  // newly stored, acknowledged or not
};

// Stores one assembled scan, acknowledges it and hands it to its map's worker, in one write of
// its map (StreamMaps). Not OK: the stream ends with it.
grpc::Status TakeScan(engine::ServiceContext& service, grpc::ServerContext* context,
                      const std::shared_ptr<AckStream>& acks, StreamMaps* maps,
                      AssembledScan assembled, const std::string& owner, StreamTally* tally) {
  const v1::ScanHeader header = assembled.header;
  if (absl::Status s = maps->BeginWrite(header.map_id()); !s.ok()) return ToGrpcStatus(s);
  const std::shared_ptr<void> write(nullptr,
                                    [maps, &header](void*) { maps->EndWrite(header.map_id()); });
  ValidatedScan scan;
  storage::InsertResult stored;
  if (grpc::Status s =
          StoreScan(service, context, header, std::move(assembled), owner, &scan, &stored);
      !s.ok()) {
    return s;
  }
  if (!stored.duplicate) ++tally->stored_new;
  // Committed. After shutdown began it stays unacknowledged; the client resumes and gets a
  // duplicate acknowledgement for it (and the worker registers it at the next start).
  if (service.draining.load()) return DrainingStatus();
  acks->Push(ReceivedAck(header, stored));
  ++tally->acked;
  if (stored.duplicate) {
    ++tally->duplicates;
    return grpc::Status::OK;
  }
  if (service.workers == nullptr) return grpc::Status::OK;
  if (absl::Status s =
          EnqueueRegistration(service, acks, RegistrationJobFor(stored.scan_id, &scan));
      !s.ok()) {
    if (absl::IsUnavailable(s)) return DrainingStatus();
    if (absl::IsAborted(s)) return ToGrpcStatus(s);  // the map is being deleted
    spdlog::error("map {}: {}", header.map_id(), std::string(s.message()));
  }
  return grpc::Status::OK;
}

}  // namespace

grpc::Status IngestService::StreamScans(
    grpc::ServerContext* context, grpc::ServerReaderWriter<v1::ScanAck, v1::ScanUpload>* stream) {
  absl::StatusOr<Principal> principal = access_.Admit(*context, kStreamScansMethod);
  if (!principal.ok()) return ToGrpcStatus(principal.status());
  absl::StatusOr<std::shared_ptr<void>> quota =
      access_.OpenStream(*context, *principal, kStreamScansMethod);
  if (!quota.ok()) {
    context->AddTrailingMetadata(wire::kRetryAfterMsKey, std::to_string(kQuotaRetryAfterMs));
    return ToGrpcStatus(quota.status());
  }
  auto acks = std::make_shared<AckStream>(stream, &context_.draining);
  StreamMaps maps(&context_.maps);
  ScanAssembler assembler(context_.limits, &partial_scans_);
  v1::ScanUpload message;
  StreamTally tally;
  PendingCharge charge(access_, *principal);
  // Sessions are bound to the token that opens them (storage::ScanRecord::session_owner).
  const std::string owner = access_.enabled() ? principal->token_id : std::string();
  // Every return goes through here: the writer thread stops before the stream goes away.
  auto finish = [&](grpc::Status status) {
    acks->Close();
    return status;
  };
  StreamWatchdog::Watch watch(&watchdog_, context);
  auto read = [&] {
    watch.BeginRead(assembler.in_progress());
    const bool more = stream->Read(&message);
    watch.EndRead();
    return more;
  };
  while (read()) {
    context_.writer_activity.Touch();  // the query lane yields while scans arrive
    if (context_.draining.load()) return finish(DrainingStatus());
    if (acks->broken())
      return finish(grpc::Status(grpc::StatusCode::CANCELLED, "client went away"));
    if (message.has_header()) {
      if (grpc::Status s =
              AdmitScanHeader(access_, context, *principal, message.header(), &maps, &charge);
          !s.ok()) {
        return finish(s);
      }
    }
    absl::StatusOr<std::optional<AssembledScan>> step = assembler.Add(message);
    if (!step.ok()) {
      spdlog::warn("{}: upload refused: {}", context->peer(), std::string(step.status().message()));
      if (assembler.refused_by_budget()) {
        context->AddTrailingMetadata(wire::kRetryAfterMsKey,
                                     std::to_string(kPartialScanRetryAfterMs));
      }
      return finish(ToGrpcStatus(step.status()));
    }
    if (!step->has_value()) continue;  // more chunks of this scan to come
    const uint64_t stored_before = tally.stored_new;
    grpc::Status taken = TakeScan(context_, context, acks, &maps, std::move(**step), owner, &tally);
    if (tally.stored_new > stored_before) charge.Keep();
    charge.GiveBack();
    if (!taken.ok()) return finish(taken);
  }
  if (watch.cancelled()) {  // the client sees CANCELLED
    return finish(grpc::Status(grpc::StatusCode::CANCELLED, "upload stream idle"));
  }
  if (assembler.in_progress()) {
    return finish(
        grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                     "stream ended in the middle of a chunked scan; its chunks do not add up"));
  }
  // The client half-closed: send the registration acks still owed on this stream, then end.
  acks->WaitForRegistrations(context);
  if (context_.draining.load()) return finish(DrainingStatus());
  // A map deleted meanwhile (Admin.DeleteMap, forced): what it stored is gone with it.
  if (absl::Status s = maps.CheckNoneDeleted(); !s.ok()) return finish(ToGrpcStatus(s));
  spdlog::info("{}: upload stream closed, {} scans acknowledged ({} duplicates)", context->peer(),
               tally.acked, tally.duplicates);
  return finish(grpc::Status::OK);
}

grpc::Status IngestService::GetSessionState(grpc::ServerContext* context,
                                            const v1::GetSessionStateRequest* request,
                                            v1::SessionState* response) {
  return access_.Gate(*context, "/hybridmap.v1.Ingest/GetSessionState", request->map_id(),
                      [&] { return DoGetSessionState(request, response); });
}

grpc::Status IngestService::DoGetSessionState(const v1::GetSessionStateRequest* request,
                                              v1::SessionState* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  if (absl::Status s = engine::ValidateSessionId(request->session_id(), "session_id"); !s.ok()) {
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
    response->set_first_missing_seq(1);
    return grpc::Status::OK;
  }
  if (!session.ok()) return ToGrpcStatus(session.status());
  response->set_exists(true);
  response->set_robot_id(session->robot_name);
  response->set_last_seq(session->last_seq);
  response->set_scan_count(session->scan_count);
  response->set_own_odom_frame(session->own_odom_frame);
  response->set_fingerprint(session->fingerprint);
  response->set_first_missing_seq(session->first_missing_seq);
  return grpc::Status::OK;
}

}  // namespace hybridmap::service
