// Uploading a sequence of scans of one (map, robot, session) over Ingest.StreamScans.
//
//   client::Client client(client::CreateChannel(address));
//   client::ScanUploader uploader(client, {map, robot, session}, options);
//   client::UploadResult result = uploader.Run(source);   // blocks until done or failed
//
// What Run does:
//  - resume: before every (re)start of the stream it asks GetSessionState and skips every seq <=
//    last_seq, so nothing is sent or stored twice after a disconnect or a server restart;
//  - streams scan i of the source as seq i + 1 (Draco-encoded, chunked per ingest.proto), keeping
//    at most `max_unacked_scans` un-acknowledged scans in flight, and reads one ack per scan in
//    order (a `duplicate` ack counts as acknowledged);
//  - retries UNAVAILABLE and DEADLINE_EXCEEDED with exponential backoff + jitter (backoff.h); a
//    stream that waits longer than `ack_timeout` for an ack is cancelled and retried; it gives
//    up after `give_up_without_progress` without a newly acknowledged scan;
//  - stops at the first non-retryable status (INVALID_ARGUMENT, NOT_FOUND, RESOURCE_EXHAUSTED,
//    FAILED_PRECONDITION, ...), or at a scan the source cannot produce or encode, and reports it
//    with the seq (and name) of the scan and the server's message. Scans acknowledged before stay
//    stored.
//
// Thread safety: one Run at a time per uploader; Run calls the source and the progress callback
// on the calling thread (plus one internal watchdog thread that only cancels the stream).
#ifndef HYBRIDMAP_CLIENT_SCAN_UPLOADER_H_
#define HYBRIDMAP_CLIENT_SCAN_UPLOADER_H_

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "client/backoff.h"
#include "client/client.h"
#include "core/draco_codec.h"
#include "core/point_cloud.h"
#include "core/pose.h"

namespace hybridmap::client {

// One scan as a robot, a recording or the simulator produces it.
struct Scan {
  int64_t stamp_ns = 0;    // sensor time stamp, ns, >= 0
  core::Pose odom_pose;    // odometry `map ← base` at stamp_ns
  core::Pose extrinsic;    // sensor mounting `base ← sensor`
  core::PointCloud cloud;  // points in the sensor frame, metres; not empty
  std::string name;        // what error messages call the scan (a file path); may be empty
};

// Where the scans come from. Scan i is uploaded as seq i + 1.
//  - size() is the number of scans; it is read once at the start of Run and must not shrink.
//  - Get(i) is called with increasing i, normally once each; after a reconnect it may be called
//    again for an i it already returned (it must return the same scan then). It may block (a live
//    source waiting for its next scan). A non-OK status stops the upload with that status.
//  - Scans at or below the session's last durable seq are never requested.
class ScanSource {
 public:
  virtual ~ScanSource() = default;
  virtual size_t size() const = 0;
  virtual absl::StatusOr<Scan> Get(size_t index) = 0;
};

enum class SensorKind { kUnspecified, kLidar2dRotating, kTofCamera, kLidar3d, kDepthCamera };

struct UploadTarget {
  std::string map_id;  // must exist
  std::string robot_id;
  std::string session_id;  // see MakeSessionId
};

// Un-acknowledged scans in flight on one stream.
inline constexpr size_t kDefaultMaxUnackedScans = 16;
// A stream waiting this long for an ack (or to write) is cancelled and retried.
inline constexpr std::chrono::milliseconds kDefaultAckTimeout{30'000};

// Progress after each acknowledged (or resume-skipped) scan.
struct UploadProgress {
  size_t total = 0;  // scans of the source
  size_t done = 0;   // acked + skipped_by_resume
  size_t acked = 0;
  size_t skipped_by_resume = 0;
  uint64_t bytes_sent = 0;   // payload bytes written, retransmissions included
  uint64_t bytes_acked = 0;  // payload bytes of acknowledged scans
  size_t retries = 0;
};

struct UploadOptions {
  core::DracoEncodeOptions encode;
  SensorKind sensor_kind = SensorKind::kUnspecified;
  size_t max_unacked_scans = kDefaultMaxUnackedScans;  // >= 1
  BackoffOptions backoff;
  std::chrono::milliseconds give_up_without_progress = kDefaultGiveUpWithoutProgress;
  std::chrono::milliseconds ack_timeout = kDefaultAckTimeout;
  std::function<void(const UploadProgress&)> on_progress;  // optional
  uint64_t jitter_seed = 0;                                // 0: random
};

struct UploadSummary {
  size_t total = 0;
  size_t acked = 0;               // acknowledgements received (duplicates included)
  size_t duplicates = 0;          // acks flagged duplicate: already stored, not stored again
  size_t skipped_by_resume = 0;   // seqs the session already held (GetSessionState), not sent
  uint64_t resumed_from_seq = 0;  // the session's last_seq when Run started (0: fresh session)
  size_t retries = 0;             // reconnect attempts
  size_t scans_sent = 0;          // scans written, retransmissions included
  uint64_t bytes_sent = 0;        // payload bytes written, retransmissions included
  uint64_t bytes_acked = 0;
  // True when every scan of the source is stored (acked or skipped by resume).
  bool complete() const { return acked + skipped_by_resume >= total; }
};

struct UploadResult {
  absl::Status status;  // OK only when every scan is stored
  UploadSummary summary;
  uint64_t failed_seq = 0;  // the scan the error is about (0 when none)
};

// `<robot>.<run>` with every character outside [A-Za-z0-9_.:/-] replaced by '_', at most 128
// characters: a stable session id, so that re-running the same upload resumes it.
std::string MakeSessionId(absl::string_view robot_id, absl::string_view run_name);

class ScanUploader {
 public:
  // `client` must outlive the uploader.
  ScanUploader(Client& client, UploadTarget target, UploadOptions options);

  UploadResult Run(ScanSource& source);

 private:
  Client& client_;
  const UploadTarget target_;
  const UploadOptions options_;
};

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_SCAN_UPLOADER_H_
