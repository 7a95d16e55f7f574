// Turns the messages of an upload stream into validated scans ready to store.
//
// ScanAssembler reassembles chunks; ValidateScan checks everything about a complete scan before
// anything is written. Both are pure (no I/O), so their rules are unit tested without a server.
// Not thread-safe: one ScanAssembler per stream.
#ifndef HYBRIDMAP_SERVICE_SCAN_INTAKE_H_
#define HYBRIDMAP_SERVICE_SCAN_INTAKE_H_

#include <optional>
#include <string>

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

class ScanAssembler {
 public:
  explicit ScanAssembler(const engine::IngestLimits& limits) : limits_(limits) {}

  // Feeds one message. Returns the complete scan after its last chunk, std::nullopt while more
  // chunks are expected, or an error (INVALID_ARGUMENT / RESOURCE_EXHAUSTED naming the field)
  // after which the assembler is reset.
  absl::StatusOr<std::optional<AssembledScan>> Add(v1::ScanUpload& message);
  // True while a scan's chunks are partly received.
  bool in_progress() const { return in_progress_; }

 private:
  absl::Status Fail(absl::Status status);

  engine::IngestLimits limits_;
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
