// Turns the messages of an upload stream into validated scans ready to store.
//
// ScanAssembler reassembles chunks; ValidateScan checks everything about a complete scan before
// anything is written. Both are pure (no I/O), so their rules are unit tested without a server.
// Not thread-safe: one ScanAssembler per stream.
#ifndef HYBRIDMAP_SERVICE_SCAN_INTAKE_H_
#define HYBRIDMAP_SERVICE_SCAN_INTAKE_H_

#include <mutex>
#include <optional>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/point_cloud.h"
#include "engine/ingest_limits.h"
#include "engine/names.h"
#include "hybridmap/v1/ingest.pb.h"
#include "storage/map_store.h"

namespace hybridmap::service {

// Checks an encoding's fields (codec, version present, point count within the cap, bits);
// messages name them as `field`.codec and so on.
absl::Status ValidateEncoding(const v1::PointCloudEncoding& encoding, absl::string_view field,
                              const engine::IngestLimits& limits);
// Decodes a payload and checks it against its (validated) encoding: Draco version, point count,
// intensity; decoding errors name `data_field`, mismatches `field`.*.
absl::StatusOr<core::PointCloud> DecodePayload(const std::string& payload,
                                               const v1::PointCloudEncoding& encoding,
                                               absl::string_view field,
                                               absl::string_view data_field,
                                               const engine::IngestLimits& limits);

// Checks the header alone: ids, seq, stamp, poses, encoding fields, sizes against the caps.
absl::Status ValidateHeader(const v1::ScanHeader& header, const engine::IngestLimits& limits);

struct AssembledScan {
  v1::ScanHeader header;
  std::string payload;
};

// The bytes of partly received scans held by every stream's ScanAssembler, against one limit
// (engine::IngestLimits::max_partial_scan_bytes). Thread-safe.
class PartialScanBudget {
 public:
  explicit PartialScanBudget(size_t max_bytes) : max_bytes_(max_bytes) {}
  // Takes `bytes` when they fit beside what is held; false (nothing taken) when not.
  bool TryTake(size_t bytes);
  void Give(size_t bytes);
  size_t held() const;
  size_t max_bytes() const { return max_bytes_; }

 private:
  const size_t max_bytes_;
  mutable std::mutex mu_;
  size_t held_ ABSL_GUARDED_BY(mu_) = 0;
};

// The wait a refusal by the PartialScanBudget asks for (wire::kRetryAfterMsKey).
inline constexpr int kPartialScanRetryAfterMs = 1000;

class ScanAssembler {
 public:
  // `budget` (optional, not owned, outlives the assembler): each scan's header.payload_bytes is
  // taken from it at its first chunk and given back after its last one, on an error, or when the
  // assembler goes.
  explicit ScanAssembler(const engine::IngestLimits& limits, PartialScanBudget* budget = nullptr)
      : limits_(limits), budget_(budget) {}
  ~ScanAssembler() { GiveBack(); }
  ScanAssembler(const ScanAssembler&) = delete;
  ScanAssembler& operator=(const ScanAssembler&) = delete;

  // Feeds one message. Returns the complete scan after its last chunk, std::nullopt while more
  // chunks are expected, or an error (INVALID_ARGUMENT / RESOURCE_EXHAUSTED naming the field)
  // after which the assembler is reset. RESOURCE_EXHAUSTED with refused_by_budget(): the budget
  // holds no room for the scan now (retry in kPartialScanRetryAfterMs).
  absl::StatusOr<std::optional<AssembledScan>> Add(v1::ScanUpload& message);
  // True while a scan's chunks are partly received.
  bool in_progress() const { return in_progress_; }
  // The last Add failed because the PartialScanBudget was full.
  bool refused_by_budget() const { return refused_by_budget_; }

 private:
  absl::Status Fail(absl::Status status);
  absl::Status TakeBudget(size_t bytes);
  void GiveBack();

  engine::IngestLimits limits_;
  PartialScanBudget* const budget_;
  size_t taken_ = 0;  // from budget_, for the scan in progress
  bool refused_by_budget_ = false;
  bool in_progress_ = false;
  uint32_t next_chunk_ = 0;
  uint32_t chunk_count_ = 0;
  AssembledScan current_;
};

// A scan ready to store, with its decoded cloud (sensor frame) for the registration worker.
struct ValidatedScan {
  storage::ScanRecord record;
  core::PointCloud cloud;
};

// Decodes the payload and checks it against its header (codec, version, point count, finite
// points), then builds the record to store. Nothing is written here. `scan` comes from a
// ScanAssembler, which validated its header (ValidateHeader) when the scan's first chunk arrived.
absl::StatusOr<ValidatedScan> ValidateScan(AssembledScan scan, const engine::IngestLimits& limits);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_SCAN_INTAKE_H_
