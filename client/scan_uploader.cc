#include "client/scan_uploader.h"

#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <set>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "client/grpc_status.h"
#include "client/proto_conversion.h"
#include "client/scan_message.h"
#include "core/scan_outliers.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "proto/wire.h"

namespace hybridmap::client {
namespace {

using Clock = std::chrono::steady_clock;

// Longest session id ingest.proto accepts.
constexpr size_t kMaxSessionIdLength = 128;

// CANCELLED: the server ended the stream (one it waited on for upload_idle_ms, while the source
// took long for its next scan; the uploader's own cancellations answer otherwise).
bool IsRetryable(absl::StatusCode code) {
  return code == absl::StatusCode::kUnavailable || code == absl::StatusCode::kDeadlineExceeded ||
         code == absl::StatusCode::kCancelled;
}

// A refusal by quota is retried after at most this long, whatever the server asks.
constexpr std::chrono::milliseconds kMaxQuotaWait{60'000};

// The wait a refusal by quota asks for (RESOURCE_EXHAUSTED with wire::kRetryAfterMsKey in its
// trailing metadata), zero for any other answer.
std::chrono::milliseconds RetryAfter(const grpc::Status& status,
                                     const grpc::ClientContext& context) {
  if (status.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) {
    return std::chrono::milliseconds(0);
  }
  const auto& trailers = context.GetServerTrailingMetadata();
  const auto it = trailers.find(wire::kRetryAfterMsKey);
  int64_t ms = 0;
  if (it == trailers.end() ||
      !absl::SimpleAtoi(absl::string_view(it->second.data(), it->second.size()), &ms) || ms <= 0) {
    return std::chrono::milliseconds(0);
  }
  return std::chrono::milliseconds(ms);
}

absl::Status Annotate(const absl::Status& status, absl::string_view context) {
  return absl::Status(status.code(), absl::StrCat(context, ": ", status.message()));
}

bool IsRegistrationAck(const v1::ScanAck& ack) {
  return ack.state() == v1::SCAN_STATE_REGISTERED || ack.state() == v1::SCAN_STATE_UNREGISTERED ||
         ack.state() == v1::SCAN_STATE_HELD;
}

// Cancels a stream that has been blocked (armed) for longer than the timeout of the arming.
class Watchdog {
 public:
  explicit Watchdog(grpc::ClientContext* context)
      : context_(context), thread_([this] { Loop(); }) {}
  ~Watchdog() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  void Arm(std::chrono::milliseconds timeout) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      armed_ = true;
      timeout_ = timeout;
      ++generation_;
    }
    cv_.notify_all();
  }
  void Disarm() {
    std::lock_guard<std::mutex> lock(mu_);
    armed_ = false;
  }
  bool fired() {
    std::lock_guard<std::mutex> lock(mu_);
    return fired_;
  }

 private:
  void Loop() {
    std::unique_lock<std::mutex> lock(mu_);
    while (!stop_) {
      if (!armed_) {
        cv_.wait(lock);
        continue;
      }
      const uint64_t generation = generation_;
      const bool woken = cv_.wait_until(lock, Clock::now() + timeout_, [&] {
        return stop_ || !armed_ || generation_ != generation;
      });
      if (!woken) {
        fired_ = true;
        context_->TryCancel();
        return;
      }
    }
  }

  grpc::ClientContext* const context_;
  std::mutex mu_;
  std::chrono::milliseconds timeout_{0};  // guarded by mu_
  std::condition_variable cv_;
  bool stop_ = false;        // guarded by mu_
  bool armed_ = false;       // guarded by mu_
  bool fired_ = false;       // guarded by mu_
  uint64_t generation_ = 0;  // guarded by mu_
  std::thread thread_;       // last: starts after the members above exist
};

class ScopedArm {
 public:
  ScopedArm(Watchdog& watchdog, std::chrono::milliseconds timeout) : watchdog_(watchdog) {
    watchdog_.Arm(timeout);
  }
  ~ScopedArm() { watchdog_.Disarm(); }
  ScopedArm(const ScopedArm&) = delete;
  ScopedArm& operator=(const ScopedArm&) = delete;

 private:
  Watchdog& watchdog_;
};

// An encoded scan waiting for its acknowledgement.
struct Pending {
  uint64_t seq = 0;
  std::string name;
  uint64_t payload_bytes = 0;
  std::vector<v1::ScanUpload> messages;
};

// The state of one ScanUploader::Run.
class UploadRun {
 public:
  UploadRun(Client& client, const UploadTarget& target, const UploadOptions& options,
            ScanSource& source)
      : client_(client),
        target_(target),
        options_(options),
        source_(source),
        stub_(v1::Ingest::NewStub(client.channel())),
        backoff_(options.backoff,
                 options.jitter_seed != 0 ? options.jitter_seed : std::random_device{}()) {}

  UploadResult Run();

 private:
  // One StreamScans call: how far it got and how it failed.
  struct StreamState {
    size_t written = 0;  // entries of window_ written on this stream
    absl::Status load_error;
    uint64_t load_error_seq = 0;
    bool write_failed = false;
    bool read_failed = false;
  };
  absl::Status Resume();
  // FAILED_PRECONDITION when the stored session holds another recording than the target's.
  absl::Status CheckFingerprint(const SessionState& state) const;
  absl::Status Stream();
  // Writes the scans of window_ not yet written, loading more from the source, until
  // max_unacked_scans are written and unacked, the source is done, or a load or a write fails.
  void WriteWindow(grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>& stream,
                   Watchdog& watchdog, StreamState* st);
  // What a stream that was not cut by an out-of-order ack ended with, after Finish gave
  // `status`; `drained`: every written scan was acknowledged.
  absl::Status StreamOutcome(const StreamState& st, bool drained, grpc::Status status,
                             bool watchdog_fired);
  // Loads scan `seq` into window_; with skip_bad_scans a bad scan is recorded and left out.
  absl::Status LoadScan(uint64_t seq);
  // Reads scan `seq` from the source, checks it and encodes it.
  absl::StatusOr<Pending> PrepareScan(uint64_t seq);
  // Removes the scan's stray points (remove_outliers) and refuses non-finite or far ones.
  absl::Status CheckPoints(uint64_t seq, const std::string& context, core::PointCloud* cloud);
  // The next seq to send after `seq`: bad scans (skip_bad_scans) are left out.
  uint64_t NextSeq(uint64_t seq) const {
    ++seq;
    while (bad_seqs_.count(seq) > 0) ++seq;
    return seq;
  }
  // Every scan of the source is stored or left out as bad.
  bool Finished() const { return NextSeq(confirmed_) > summary_.total; }
  // Reads acks until the RECEIVED ack of window_.front(), collecting registration acks on the
  // way; false when the stream ended (sets *read_failed) or the ack is out of order (sets fatal_).
  bool ReadAck(grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>& stream, Watchdog& watchdog,
               size_t& written, bool* read_failed);
  // After the last RECEIVED ack: half-closes, then (wait_for_registration) reads the registration
  // acks until the server ends the call. False for a RECEIVED ack nothing was written for.
  bool DrainRegistrations(grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>& stream,
                          grpc::ClientContext& context, Watchdog& watchdog);
  void RecordRegistration(const v1::ScanAck& ack);
  // How long one read or write may block: longer while registration acks are outstanding.
  std::chrono::milliseconds WaitBound() const {
    return awaiting_registration_.empty()
               ? options_.ack_timeout
               : std::max(options_.ack_timeout, options_.registration_wait);
  }
  std::string ScanContext(uint64_t seq, absl::string_view name) const;
  void MarkProgress();
  void ReportProgress(const RegistrationResult* registration = nullptr) const;
  UploadResult Result(absl::Status status) {
    const size_t results = summary_.registered + summary_.unregistered + summary_.held;
    summary_.registration_unknown = stored_new_ > results ? stored_new_ - results : 0;
    return {std::move(status), summary_, failed_seq_, bad_input_, std::move(registrations_)};
  }

  Client& client_;
  const UploadTarget& target_;
  const UploadOptions& options_;
  ScanSource& source_;
  std::unique_ptr<v1::Ingest::Stub> stub_;
  Backoff backoff_;

  UploadSummary summary_;
  uint64_t confirmed_ = 0;      // highest seq known to be stored
  std::deque<Pending> window_;  // consecutive seqs from confirmed_ + 1, encoded, not yet acked
  bool resumed_once_ = false;
  bool fatal_ = false;  // the last error must not be retried
  // The last stream was refused by a quota: retry after this (0: it was not).
  std::chrono::milliseconds retry_after_{0};
  uint64_t failed_seq_ = 0;
  bool bad_input_ = false;       // the error is about a scan the client could not send
  std::set<uint64_t> bad_seqs_;  // skip_bad_scans: seqs left out
  uint64_t prepared_up_to_ = 0;  // highest seq prepared (its outliers counted) so far
  Clock::time_point last_progress_;
  // Registration acks: seqs newly stored on the current stream still waiting for theirs, scans
  // newly stored by the run, the results received.
  std::set<uint64_t> awaiting_registration_;
  size_t stored_new_ = 0;
  std::vector<RegistrationResult> registrations_;
};

UploadResult UploadRun::Run() {
  summary_.total = source_.size();
  last_progress_ = Clock::now();
  if (options_.max_unacked_scans == 0) {
    return Result(absl::InvalidArgumentError("max_unacked_scans must be >= 1"));
  }
  while (true) {
    retry_after_ = std::chrono::milliseconds(0);
    absl::Status status = Resume();
    if (status.ok() && !Finished()) status = Stream();
    if (status.ok()) return Result(absl::OkStatus());
    if (fatal_ || (!IsRetryable(status.code()) && retry_after_.count() == 0)) {
      return Result(status);
    }
    const auto idle = Clock::now() - last_progress_;
    if (retry_after_.count() > 0 && retry_after_ > options_.give_up_without_progress - idle) {
      // A quota that frees only later than this upload would wait (bytes per day): stop now.
      return Result(absl::Status(
          status.code(),
          absl::StrCat(
              status.message(), " (not retried: the wait is longer than the ",
              std::chrono::duration_cast<std::chrono::seconds>(options_.give_up_without_progress)
                  .count(),
              " s the upload waits without progress)")));
    }
    if (idle >= options_.give_up_without_progress) {
      return Result(absl::Status(
          status.code(),
          absl::StrCat(
              "giving up after ", std::chrono::duration_cast<std::chrono::seconds>(idle).count(),
              " s without progress (", summary_.retries, " retries): ", status.message())));
    }
    ++summary_.retries;
    ReportProgress();
    std::this_thread::sleep_for(std::max(backoff_.Next(), std::min(retry_after_, kMaxQuotaWait)));
  }
}

void UploadRun::MarkProgress() {
  last_progress_ = Clock::now();
  backoff_.Reset();
  ReportProgress();
}

void UploadRun::ReportProgress(const RegistrationResult* registration) const {
  if (!options_.on_progress) return;
  UploadProgress progress;
  progress.total = summary_.total;
  progress.acked = summary_.acked;
  progress.skipped_by_resume = summary_.skipped_by_resume;
  progress.done = summary_.acked + summary_.skipped_by_resume + summary_.bad_scans.size();
  progress.bytes_sent = summary_.bytes_sent;
  progress.bytes_acked = summary_.bytes_acked;
  progress.retries = summary_.retries;
  progress.registered = summary_.registered;
  progress.unregistered = summary_.unregistered;
  progress.registration = registration;
  options_.on_progress(progress);
}

std::string UploadRun::ScanContext(uint64_t seq, absl::string_view name) const {
  return name.empty() ? absl::StrCat("scan seq ", seq)
                      : absl::StrCat("scan seq ", seq, " (", name, ")");
}

absl::Status UploadRun::CheckFingerprint(const SessionState& state) const {
  if (!state.exists || state.fingerprint.empty() || target_.session_fingerprint.empty() ||
      state.fingerprint == target_.session_fingerprint) {
    return absl::OkStatus();
  }
  return absl::FailedPreconditionError(absl::StrCat(
      "session ", target_.session_id, " of map ", target_.map_id,
      " holds another recording (fingerprint ", state.fingerprint.substr(0, 12), "…, this one ",
      target_.session_fingerprint.substr(0, 12), "…; ", state.scan_count,
      " scans stored): nothing was uploaded. A new run recorded into a directory of the same name "
      "needs a session of its own: upload it with --session NAME (or rename the directory)"));
}

absl::Status UploadRun::Resume() {
  absl::StatusOr<SessionState> state = client_.GetSessionState(target_.map_id, target_.session_id);
  if (!state.ok()) {
    return Annotate(state.status(), absl::StrCat("GetSessionState(", target_.map_id, ", ",
                                                 target_.session_id, ")"));
  }
  if (state->exists && state->robot_id != target_.robot_id) {
    fatal_ = true;
    return absl::FailedPreconditionError(absl::StrCat("session ", target_.session_id,
                                                      " belongs to robot ", state->robot_id,
                                                      ", not ", target_.robot_id));
  }
  if (absl::Status s = CheckFingerprint(*state); !s.ok()) {
    fatal_ = true;
    return s;
  }
  // Stored without a gap: a seq after a gap (another client's, or a lost one) is no reason to
  // skip what the server lacks.
  uint64_t contiguous = state->first_missing_seq > 0 ? state->first_missing_seq - 1 : 0;
  // A seq this run left out as bad is a gap it made itself: what it acknowledged after it counts.
  if (bad_seqs_.count(contiguous + 1) > 0) contiguous = std::max(contiguous, confirmed_);
  if (!resumed_once_) {
    summary_.resumed_from_seq = contiguous;
    resumed_once_ = true;
  }
  if (contiguous < confirmed_) {
    fatal_ = true;
    return absl::DataLossError(absl::StrCat("session ", target_.session_id,
                                            " reports seqs stored up to ", contiguous, " but seq ",
                                            confirmed_, " was acknowledged"));
  }
  const uint64_t stored = std::min<uint64_t>(contiguous, summary_.total);
  if (stored > confirmed_) {
    summary_.skipped_by_resume += stored - confirmed_;
    confirmed_ = stored;
    while (!window_.empty() && window_.front().seq <= confirmed_) window_.pop_front();
    if (!window_.empty() && window_.front().seq != NextSeq(confirmed_)) window_.clear();
    MarkProgress();
  }
  return absl::OkStatus();
}

absl::Status UploadRun::LoadScan(uint64_t seq) {
  absl::StatusOr<Pending> pending = PrepareScan(seq);
  prepared_up_to_ = std::max(prepared_up_to_, seq);
  if (pending.ok()) {
    window_.push_back(*std::move(pending));
    return absl::OkStatus();
  }
  if (!options_.skip_bad_scans) return pending.status();
  bad_seqs_.insert(seq);
  summary_.bad_scans.push_back({seq, std::string(pending.status().message())});
  ReportProgress();
  return absl::OkStatus();
}

absl::Status UploadRun::CheckPoints(uint64_t seq, const std::string& context,
                                    core::PointCloud* cloud) {
  for (size_t i = 0; i < cloud->size(); ++i) {
    if (!cloud->points[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(context, ": point ", i, " is not finite"));
    }
  }
  if (options_.remove_outliers) {
    const core::OutlierRemoval removed = core::RemoveFarOutliers(cloud);
    if (removed.removed > 0 && seq > prepared_up_to_) {  // counted once per scan
      summary_.outlier_points += removed.removed;
      ++summary_.scans_with_outliers;
      summary_.farthest_outlier_m = std::max(summary_.farthest_outlier_m, removed.farthest_m);
    }
  }
  for (size_t i = 0; i < cloud->size(); ++i) {
    const Eigen::Vector3f& p = cloud->points[i];
    if (p.cwiseAbs().maxCoeff() > kMaxScanCoordinateM) {
      return absl::InvalidArgumentError(absl::StrCat(
          context, ": point ", i, " at (", p.x(), ", ", p.y(), ", ", p.z(), ") is more than ",
          kMaxScanCoordinateM, " m from the sensor: not a measurement in metres"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<Pending> UploadRun::PrepareScan(uint64_t seq) {
  // The wait for the source (a robot between scans) is not the server's lack of progress.
  const Clock::time_point asked = Clock::now();
  absl::StatusOr<Scan> scan = source_.Get(seq - 1);
  last_progress_ += Clock::now() - asked;
  if (!scan.ok()) return Annotate(scan.status(), ScanContext(seq, ""));
  const std::string context = ScanContext(seq, scan->name);
  if (scan->stamp_ns < 0) {
    return absl::InvalidArgumentError(absl::StrCat(context, ": negative time stamp"));
  }
  if (absl::Status s = CheckPoints(seq, context, &scan->cloud); !s.ok()) return s;
  const SensorKind kind = scan->sensor_kind.value_or(options_.sensor_kind);
  core::DracoEncodeOptions encode = options_.encode;
  if (kind == SensorKind::kLidar2dPlanar) {
    encode.quantization_bits =
        std::max(encode.quantization_bits, options_.planar_laser_quantization_bits);
  }
  absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(scan->cloud, encode);
  if (!encoded.ok()) return Annotate(encoded.status(), context);
  // The server's first check of a payload (ingest.proto: INVALID_ARGUMENT), made here so that
  // an encoding it would refuse is the user's to fix, not a server error.
  if (auto header = core::InspectDraco(encoded->bytes, core::DracoDecodeLimits{}); !header.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(context, ": its encoding at ", encode.quantization_bits,
                     " quantisation bits would be refused by the server (",
                     header.status().message(), "): use more quantisation bits"));
  }
  ScanHeaderFields fields;
  fields.map_id = target_.map_id;
  fields.robot_id = target_.robot_id;
  fields.session_id = target_.session_id;
  fields.seq = seq;
  fields.stamp_ns = scan->stamp_ns;
  fields.odom_pose = scan->odom_pose;
  fields.extrinsic = scan->extrinsic;
  fields.sensor_kind = ToProto(kind);
  fields.own_odom_frame = target_.own_odom_frame;
  fields.session_fingerprint = target_.session_fingerprint;
  absl::StatusOr<std::vector<v1::ScanUpload>> messages = BuildScanUploads(fields, *encoded);
  if (!messages.ok()) return Annotate(messages.status(), context);
  return Pending{seq, scan->name, encoded->bytes.size(), std::move(*messages)};
}

void UploadRun::RecordRegistration(const v1::ScanAck& ack) {
  RegistrationResult result;
  result.seq = ack.seq();
  result.scan_id = ack.scan_id();
  result.state = FromProto(ack.state());
  result.corrected_pose = FromProto(ack.corrected_pose());
  result.quality = FromProto(ack.quality());
  result.version = ack.version();
  result.reason = ack.reason();
  if (result.state == ScanState::kRegistered) {
    ++summary_.registered;
  } else if (result.state == ScanState::kHeld) {
    ++summary_.held;
    summary_.last_held_reason = result.reason;
  } else {
    ++summary_.unregistered;
  }
  awaiting_registration_.erase(ack.seq());
  registrations_.push_back(std::move(result));
  ReportProgress(&registrations_.back());
}

bool UploadRun::ReadAck(grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>& stream,
                        Watchdog& watchdog, size_t& written, bool* read_failed) {
  v1::ScanAck ack;
  while (true) {
    {
      ScopedArm arm(watchdog, WaitBound());
      *read_failed = !stream.Read(&ack);
    }
    if (*read_failed) return false;
    if (!IsRegistrationAck(ack)) break;
    RecordRegistration(ack);
  }
  const Pending& front = window_.front();
  if (ack.seq() != front.seq) {
    fatal_ = true;
    failed_seq_ = front.seq;
    return false;
  }
  ++summary_.acked;
  if (ack.duplicate()) {
    ++summary_.duplicates;  // stored before: no registration ack follows on this stream
  } else {
    ++stored_new_;
    awaiting_registration_.insert(front.seq);
  }
  summary_.bytes_acked += front.payload_bytes;
  confirmed_ = front.seq;
  window_.pop_front();
  --written;
  MarkProgress();
  return true;
}

bool UploadRun::DrainRegistrations(grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>& stream,
                                   grpc::ClientContext& context, Watchdog& watchdog) {
  {
    ScopedArm arm(watchdog, options_.ack_timeout);
    stream.WritesDone();
  }
  if (!options_.wait_for_registration) {
    if (!awaiting_registration_.empty()) context.TryCancel();
    return true;
  }
  v1::ScanAck ack;
  while (true) {
    {
      ScopedArm arm(watchdog, WaitBound());
      if (!stream.Read(&ack)) return true;
    }
    if (!IsRegistrationAck(ack)) {
      fatal_ = true;
      failed_seq_ = ack.seq();
      return false;
    }
    RecordRegistration(ack);
  }
}

void UploadRun::WriteWindow(grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>& stream,
                            Watchdog& watchdog, StreamState* st) {
  while (st->load_error.ok() && st->written < options_.max_unacked_scans) {
    if (st->written == window_.size()) {
      const uint64_t next = NextSeq(window_.empty() ? confirmed_ : window_.back().seq);
      if (next > summary_.total) break;
      st->load_error = LoadScan(next);
      if (!st->load_error.ok()) {
        st->load_error_seq = next;
        break;
      }
      if (st->written == window_.size()) continue;  // left out as bad: the next one
    }
    const Pending& pending = window_[st->written];
    {
      ScopedArm arm(watchdog, WaitBound());
      for (const auto& message : pending.messages) {
        if (!stream.Write(message)) {
          st->write_failed = true;
          break;
        }
      }
    }
    if (st->write_failed) break;
    ++st->written;
    ++summary_.scans_sent;
    summary_.bytes_sent += pending.payload_bytes;
  }
}

absl::Status UploadRun::StreamOutcome(const StreamState& st, bool drained, grpc::Status status,
                                      bool watchdog_fired) {
  if (drained && window_.empty()) {
    // Nothing of the upload is at stake any more: a stream cancelled or ended with an error
    // while waiting for registration acks leaves those results to the map
    // (summary.registration_unknown); the scans are stored.
    status = grpc::Status::OK;
  }
  const bool in_flight = !window_.empty() && st.written > 0;
  if (watchdog_fired && !(drained && window_.empty())) {
    failed_seq_ = window_.empty() ? 0 : window_.front().seq;
    return absl::DeadlineExceededError(absl::StrCat(
        window_.empty() ? "stream" : ScanContext(window_.front().seq, window_.front().name),
        ": no progress on the stream within ", options_.ack_timeout.count(), " ms"));
  }
  if (!status.ok()) {
    if (in_flight || !window_.empty()) {
      failed_seq_ = window_.front().seq;
      return Annotate(FromGrpcStatus(status),
                      ScanContext(window_.front().seq, window_.front().name));
    }
    return Annotate(FromGrpcStatus(status), "StreamScans");
  }
  if (!st.load_error.ok()) {
    fatal_ = true;
    bad_input_ = true;
    failed_seq_ = st.load_error_seq;
    return st.load_error;
  }
  if (!Finished()) {
    return absl::UnavailableError(absl::StrCat("StreamScans ended at seq ", confirmed_, " of ",
                                               summary_.total, " without an error"));
  }
  return absl::OkStatus();
}

absl::Status UploadRun::Stream() {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>> stream =
      stub_->StreamScans(&context);
  // Scans of an earlier stream that still await a registration ack will not get it here.
  awaiting_registration_.clear();
  Watchdog watchdog(&context);
  StreamState st;
  while (true) {
    WriteWindow(*stream, watchdog, &st);
    if (st.write_failed || st.written == 0) break;
    if (!ReadAck(*stream, watchdog, st.written, &st.read_failed)) break;
  }
  // A failed write means the server ended the stream; the acks it sent before still count.
  while (st.write_failed && st.written > 0 &&
         ReadAck(*stream, watchdog, st.written, &st.read_failed)) {
  }
  // Every written scan is acknowledged when the loop ended without a failed read or write.
  const bool drained = !fatal_ && !st.write_failed && !st.read_failed;
  if (drained) DrainRegistrations(*stream, context, watchdog);
  if (fatal_) {
    context.TryCancel();
    stream->Finish();
    if (window_.empty()) {
      return absl::InternalError(absl::StrCat("server acknowledged seq ", failed_seq_,
                                              " as received, but nothing was waiting for it"));
    }
    return absl::InternalError(absl::StrCat(ScanContext(window_.front().seq, window_.front().name),
                                            ": server acknowledged another seq (out of order)"));
  }
  grpc::Status status;
  {
    ScopedArm arm(watchdog, options_.ack_timeout);
    status = stream->Finish();
  }
  retry_after_ = RetryAfter(status, context);
  return StreamOutcome(st, drained, status, watchdog.fired());
}

}  // namespace

std::string MakeSessionId(absl::string_view robot_id, absl::string_view run_name) {
  std::string id = absl::StrCat(robot_id, ".", run_name);
  for (char& c : id) {
    const bool allowed = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') ||
                         (c >= '0' && c <= '9') || c == '_' || c == '.' || c == ':' || c == '/' ||
                         c == '-';
    if (!allowed) c = '_';
  }
  if (id.size() > kMaxSessionIdLength) id.resize(kMaxSessionIdLength);
  return id;
}

ScanUploader::ScanUploader(Client& client, UploadTarget target, UploadOptions options)
    : client_(client), target_(std::move(target)), options_(std::move(options)) {}

UploadResult ScanUploader::Run(ScanSource& source) {
  UploadRun run(client_, target_, options_, source);
  return run.Run();
}

}  // namespace hybridmap::client
