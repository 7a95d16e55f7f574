// Uploading a sequence of scans of one (map, robot, session) over Ingest.StreamScans.
//
//   client::Client client(client::CreateChannel(address));
//   client::ScanUploader uploader(client, {map, robot, session}, options);
//   client::UploadResult result = uploader.Run(source);   // blocks until done or failed
//
// What Run does:
//  - resume: before every (re)start of the stream it asks GetSessionState and skips every seq
//    below the session's first_missing_seq (the first one the server lacks, never a seq after a
//    gap), so nothing is sent or stored twice after a disconnect or a server restart; a session
//    that holds another recording (its fingerprint is not UploadTarget::session_fingerprint) is
//    refused before anything is sent (FAILED_PRECONDITION), never skipped;
//  - streams scan i of the source as seq i + 1 (Draco-encoded, chunked per ingest.proto), keeping
//    at most `max_unacked_scans` un-acknowledged scans in flight, and reads one ack per scan in
//    order (a `duplicate` ack counts as acknowledged);
//  - registration: the server later sends one REGISTERED or UNREGISTERED ack per scan newly
//    stored on the stream (interleaved with RECEIVED acks); they are collected
//    (UploadResult::registrations, UploadSummary counts, the progress callback). After the last
//    RECEIVED ack the uploader half-closes and, with `wait_for_registration`, reads until the
//    server ends the call (the server first sends the stream's outstanding registration acks).
//    Scans stored on a stream that broke get their result only in the map (poll
//    Client::GetTrajectory for them, as `hybridmap upload --wait-registered` does);
//  - retries UNAVAILABLE, DEADLINE_EXCEEDED and CANCELLED (the server ended a stream it waited on
//    too long: upload_idle_ms, a source slow to give its next scan) with exponential backoff +
//    jitter (backoff.h); a stream that waits longer than `ack_timeout` for an ack is cancelled
//    and retried (while scans of the stream still await their registration ack, any ack within
//    `registration_wait` counts: a registration backlog holds acks back legitimately); it gives
//    up after `give_up_without_progress` without a newly acknowledged scan (time spent waiting
//    for the source's next scan does not count);
//  - retries a stream refused by a quota (RESOURCE_EXHAUSTED with the server's retry hint,
//    wire::kRetryAfterMsKey: too many streams, scans per second) after the hinted wait (at most a
//    minute), resuming at the session's first missing seq, within the same
//    `give_up_without_progress`; a hint longer than what is left of it (bytes per day) stops the
//    upload at once with the server's status;
//  - checks each scan before it is sent: stray points far outside the rest are removed first
//    (core/scan_outliers.h, unless `remove_outliers` is off; counted in UploadSummary), since
//    quantisation spans the bounding box; a point more than kMaxScanCoordinateM from the sensor
//    and a payload the server would refuse as implausible (too few bytes for its points, e.g. at
//    1-4 quantisation bits) are errors of that scan (UploadResult::bad_input);
//  - stops at the first non-retryable status (INVALID_ARGUMENT, NOT_FOUND, RESOURCE_EXHAUSTED,
//    FAILED_PRECONDITION, ...), or at a scan the source cannot produce or encode (unless
//    `skip_bad_scans`: then the scan's seq is left out, the scan listed in
//    UploadSummary::bad_scans, and the upload goes on), and reports it with the seq (and name) of
//    the scan and the server's message. Scans acknowledged before stay stored.
//
// Thread safety: one Run at a time per uploader; Run calls the source and the progress callback
// on the calling thread (plus one internal watchdog thread that only cancels the stream).
#ifndef HYBRIDMAP_CLIENT_SCAN_UPLOADER_H_
#define HYBRIDMAP_CLIENT_SCAN_UPLOADER_H_

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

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
  // This scan's sensor kind; unset: UploadOptions::sensor_kind. One session may mix kinds, e.g.
  // a ToF camera's frames with the planar laser's scans (kLidar2dPlanar), each scan with its own
  // extrinsic; upload them in time order, a laser scan before the 3D scan of the same stamp.
  std::optional<SensorKind> sensor_kind;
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

struct UploadTarget {
  std::string map_id;  // must exist
  std::string robot_id;
  std::string session_id;  // see MakeSessionId
  // The scans' odometry is in the robot's own frame, not the map's: the server localises the
  // session before it merges them (ingest.proto ScanHeader.own_odom_frame).
  bool own_odom_frame = false;
  // What the recording is (ingest.proto ScanHeader.session_fingerprint, e.g. RunFingerprint of
  // cli/run_directory.h): sent with every scan, and checked against the stored session's before
  // a resume. Empty: none (no check).
  std::string session_fingerprint{};
};

// Un-acknowledged scans in flight on one stream.
inline constexpr size_t kDefaultMaxUnackedScans = 16;
// A stream waiting this long for an ack (or to write) is cancelled and retried.
inline constexpr std::chrono::milliseconds kDefaultAckTimeout{30'000};
// While scans of the stream await their registration ack, the stream may stay this long without
// any ack (a backlog of registrations takes seconds) before it is cancelled. After the last
// RECEIVED ack, a cancellation for this reason does not fail the upload (every scan is stored).
inline constexpr std::chrono::milliseconds kDefaultRegistrationWait{120'000};

// The registration result of one scan, from a REGISTERED / UNREGISTERED / HELD ack.
struct RegistrationResult {
  uint64_t seq = 0;
  int64_t scan_id = 0;
  ScanState state = ScanState::kUnspecified;  // kRegistered, kUnregistered or kHeld
  core::Pose corrected_pose;                  // map ← base (odometry when unregistered)
  RegistrationQuality quality;
  int64_t version = 0;  // first map version that contains the result
  std::string reason;   // why unregistered
};

// Progress after each acknowledged (or resume-skipped) scan.
struct UploadProgress {
  size_t total = 0;  // scans of the source
  size_t done = 0;   // acked + skipped_by_resume
  size_t acked = 0;
  size_t skipped_by_resume = 0;
  uint64_t bytes_sent = 0;   // payload bytes written, retransmissions included
  uint64_t bytes_acked = 0;  // payload bytes of acknowledged scans
  size_t retries = 0;
  size_t registered = 0;    // REGISTERED acks received so far
  size_t unregistered = 0;  // UNREGISTERED acks received so far
  // The registration ack that caused this call; nullptr for other progress. Valid during the call.
  const RegistrationResult* registration = nullptr;
};

// A scan's points are metres in the sensor frame: one farther than this from the sensor is not
// a measurement (a unit mix-up, a corrupt file) and the scan is refused before it is sent.
inline constexpr double kMaxScanCoordinateM = 100'000.0;

// Position quantisation of planar-laser scans: a fan of a few hundred returns spans up to 60 m,
// where 14 bits are 1.8 mm steps (a ToF frame's 10 m: 0.3 mm); 20 bits are 0.03 mm for a few
// hundred bytes more per scan (lab SR4000 + laser through hybridmapd, seed 1: camera ATE 2.15 cm
// with the laser at 14 bits, 1.67 cm at 20; 24.2 → 24.4 MiB for 600 scans).
inline constexpr int kDefaultPlanarLaserQuantizationBits = 20;

struct UploadOptions {
  core::DracoEncodeOptions encode;
  // kLidar2dPlanar scans use this many position bits (1..30) instead of encode.quantization_bits
  // when it is more.
  int planar_laser_quantization_bits = kDefaultPlanarLaserQuantizationBits;
  SensorKind sensor_kind = SensorKind::kUnspecified;   // of scans that do not name their own
  size_t max_unacked_scans = kDefaultMaxUnackedScans;  // >= 1
  BackoffOptions backoff;
  std::chrono::milliseconds give_up_without_progress = kDefaultGiveUpWithoutProgress;
  std::chrono::milliseconds ack_timeout = kDefaultAckTimeout;
  // After the last RECEIVED ack: true reads the registration acks until the server ends the
  // call; false cancels the call at once (registration results only in the map).
  bool wait_for_registration = true;
  std::chrono::milliseconds registration_wait = kDefaultRegistrationWait;
  std::function<void(const UploadProgress&)> on_progress;  // optional
  uint64_t jitter_seed = 0;                                // 0: random
  // Remove each scan's stray points before it is encoded (core::RemoveFarOutliers).
  bool remove_outliers = true;
  // A scan the source cannot produce or the client refuses (unreadable file, a point beyond
  // kMaxScanCoordinateM, an implausible payload) is left out instead of ending the upload; its
  // seq is never sent. More than kMaxSeqAdvance (64) bad scans in a row end the upload anyway:
  // the server refuses so large a jump.
  bool skip_bad_scans = false;
};

// A scan left out by UploadOptions::skip_bad_scans.
struct BadScan {
  uint64_t seq = 0;
  std::string reason;  // the error, naming the scan
};

struct UploadSummary {
  size_t total = 0;
  size_t acked = 0;              // acknowledgements received (duplicates included)
  size_t duplicates = 0;         // acks flagged duplicate: already stored, not stored again
  size_t skipped_by_resume = 0;  // seqs the session already held (GetSessionState), not sent
  // The last seq the session held without a gap when Run started (first_missing_seq - 1; 0: a
  // fresh session); the upload continues after it.
  uint64_t resumed_from_seq = 0;
  size_t retries = 0;       // reconnect attempts
  size_t scans_sent = 0;    // scans written, retransmissions included
  uint64_t bytes_sent = 0;  // payload bytes written, retransmissions included
  uint64_t bytes_acked = 0;
  size_t registered = 0;    // REGISTERED acks received
  size_t unregistered = 0;  // UNREGISTERED acks received
  // HELD acks received: stored, not merged until the server localises the session (own_odom_frame);
  // their results show later in Client::GetTrajectory.
  size_t held = 0;
  std::string last_held_reason;  // the reason of the last HELD ack: how far the search got
  // Scans newly stored by this run whose registration ack did not arrive (the stream broke, was
  // cancelled, or wait_for_registration is off): look them up with Client::GetTrajectory.
  size_t registration_unknown = 0;
  // Stray points removed (UploadOptions::remove_outliers), the scans they were in, and the
  // largest distance of one from the box the rest of its scan is in (m).
  size_t outlier_points = 0;
  size_t scans_with_outliers = 0;
  double farthest_outlier_m = 0.0;
  std::vector<BadScan> bad_scans;  // UploadOptions::skip_bad_scans, in seq order
  // True when every scan of the source is stored (acked or skipped by resume) or left out as bad.
  bool complete() const { return acked + skipped_by_resume + bad_scans.size() >= total; }
};

struct UploadResult {
  absl::Status status;  // OK only when every scan is stored
  UploadSummary summary;
  uint64_t failed_seq = 0;  // the scan the error is about (0 when none)
  // The error is about a scan the source could not produce or the client refused before sending
  // it (the user's data, not the network or the server).
  bool bad_input = false;
  std::vector<RegistrationResult> registrations;  // in arrival order, one per scan at most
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
