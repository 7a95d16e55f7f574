#include "service/scan_intake.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/draco_codec.h"
#include "proto/wire.h"
#include "service/conversion.h"

namespace hybridmap::service {

absl::Status ValidateEncoding(const v1::PointCloudEncoding& e, absl::string_view field,
                              const engine::IngestLimits& limits) {
  if (e.codec() != core::kDracoCodecName) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".codec \"", e.codec(), "\" is not supported; expected \"draco\""));
  }
  if (e.codec_version().empty()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".codec_version is empty"));
  }
  if (e.point_count() == 0) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".point_count must be >= 1"));
  }
  if (e.point_count() > limits.max_points_per_scan) {
    return absl::ResourceExhaustedError(
        absl::StrCat(field, ".point_count ", e.point_count(), " is over the cap of ",
                     limits.max_points_per_scan, " points per scan"));
  }
  if (e.quantization_bits() < 1 || e.quantization_bits() > 30) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".quantization_bits ", e.quantization_bits(), " is outside 1..30"));
  }
  return absl::OkStatus();
}

absl::StatusOr<core::PointCloud> DecodePayload(const std::string& payload,
                                               const v1::PointCloudEncoding& encoding,
                                               absl::string_view field,
                                               absl::string_view data_field,
                                               const engine::IngestLimits& limits) {
  core::DracoDecodeLimits decode_limits;
  decode_limits.max_points = limits.max_points_per_scan;
  decode_limits.max_bytes = limits.max_scan_bytes;
  absl::StatusOr<core::DracoHeader> draco = core::InspectDraco(payload, decode_limits);
  if (!draco.ok()) {
    return absl::Status(draco.status().code(),
                        absl::StrCat(data_field, ": ", draco.status().message()));
  }
  if (draco->Version() != encoding.codec_version()) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".codec_version \"", encoding.codec_version(),
                     "\" does not match the payload's Draco ", draco->Version()));
  }
  if (draco->num_points != encoding.point_count()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".point_count ", encoding.point_count(),
                                                   " does not match the payload, which holds ",
                                                   draco->num_points, " points"));
  }
  // In a child process: Draco's decoder crashes or exhausts memory on crafted payloads.
  absl::StatusOr<core::PointCloud> cloud = core::DecodeDracoIsolated(payload, decode_limits);
  if (!cloud.ok()) {
    return absl::Status(cloud.status().code(),
                        absl::StrCat(data_field, ": ", cloud.status().message()));
  }
  if (cloud->has_intensity() != encoding.has_intensity()) {
    return absl::InvalidArgumentError(absl::StrCat(
        field, ".has_intensity is ", encoding.has_intensity() ? "true" : "false",
        " but the payload ", cloud->has_intensity() ? "has" : "has no", " intensity attribute"));
  }
  return cloud;
}

absl::Status ValidateHeader(const v1::ScanHeader& h, const engine::IngestLimits& limits) {
  if (absl::Status s = engine::ValidateName(h.map_id(), "header.map_id"); !s.ok()) return s;
  if (absl::Status s = engine::ValidateName(h.robot_id(), "header.robot_id"); !s.ok()) return s;
  if (absl::Status s = engine::ValidateSessionId(h.session_id(), "header.session_id"); !s.ok())
    return s;
  if (h.seq() == 0) return absl::InvalidArgumentError("header.seq must be >= 1");
  if (h.session_fingerprint().size() > 64 ||
      h.session_fingerprint().find_first_not_of("0123456789abcdef") != std::string::npos) {
    return absl::InvalidArgumentError(
        "header.session_fingerprint must be at most 64 characters of [0-9a-f]");
  }
  if (h.seq() > static_cast<uint64_t>(INT64_MAX)) {
    return absl::InvalidArgumentError("header.seq is larger than 2^63-1");
  }
  if (h.stamp_ns() < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("header.stamp_ns is negative (", h.stamp_ns(), ")"));
  }
  if (!h.has_odom_pose()) return absl::InvalidArgumentError("header.odom_pose is missing");
  if (auto p = PoseFromProto(h.odom_pose(), true, "header.odom_pose"); !p.ok()) return p.status();
  if (auto p = PoseFromProto(h.extrinsic(), h.has_extrinsic(), "header.extrinsic"); !p.ok()) {
    return p.status();
  }
  if (!v1::SensorKind_IsValid(h.sensor_kind())) {
    return absl::InvalidArgumentError(
        absl::StrCat("header.sensor_kind ", h.sensor_kind(), " is not a known SensorKind"));
  }
  if (absl::Status s = ValidateEncoding(h.encoding(), "header.encoding", limits); !s.ok()) {
    return s;
  }
  if (h.payload_bytes() == 0) return absl::InvalidArgumentError("header.payload_bytes is 0");
  if (h.payload_bytes() > limits.max_scan_bytes) {
    return absl::ResourceExhaustedError(absl::StrCat("header.payload_bytes ", h.payload_bytes(),
                                                     " is over the cap of ", limits.max_scan_bytes,
                                                     " bytes per scan"));
  }
  return absl::OkStatus();
}

namespace {

// Chunk 0 of a scan: it carries a valid header and a chunk count the payload can fill.
absl::Status CheckFirstChunk(const v1::ScanUpload& m, const engine::IngestLimits& limits) {
  if (m.chunk_index() != 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "chunk_index is ", m.chunk_index(), " but no scan is in progress; a scan starts at 0"));
  }
  if (!m.has_header()) return absl::InvalidArgumentError("header is missing in chunk 0 of a scan");
  if (absl::Status s = ValidateHeader(m.header(), limits); !s.ok()) return s;
  if (m.chunk_count() == 0) return absl::InvalidArgumentError("chunk_count must be >= 1");
  if (m.chunk_count() > m.header().payload_bytes()) {
    return absl::InvalidArgumentError(
        absl::StrCat("chunk_count ", m.chunk_count(), " exceeds header.payload_bytes ",
                     m.header().payload_bytes(), " (every chunk carries at least one byte)"));
  }
  return absl::OkStatus();
}

// A later chunk of the scan `seq` in progress: no header, the next index, the same count.
absl::Status CheckNextChunk(const v1::ScanUpload& m, uint64_t seq, uint32_t next_chunk,
                            uint32_t chunk_count) {
  if (m.has_header()) {
    return absl::InvalidArgumentError(
        absl::StrCat("header present in chunk ", m.chunk_index(), "; only chunk 0 carries it (seq ",
                     seq, " is still missing chunks ", next_chunk, "..", chunk_count - 1, ")"));
  }
  if (m.chunk_index() != next_chunk) {
    return absl::InvalidArgumentError(
        absl::StrCat("chunk_index ", m.chunk_index(), " out of order; expected ", next_chunk));
  }
  if (m.chunk_count() != chunk_count) {
    return absl::InvalidArgumentError(absl::StrCat("chunk_count changed from ", chunk_count, " to ",
                                                   m.chunk_count(), " within a scan"));
  }
  return absl::OkStatus();
}

// The scan an error is about, in front of it (docs/api.md "Error codes"): `scan seq 12 of session
// "r1.run": …`. Unchanged when the header does not say (no seq or no session).
absl::Status NameScan(const v1::ScanHeader& header, const absl::Status& status) {
  if (header.seq() == 0 || header.session_id().empty()) return status;
  return absl::Status(status.code(), absl::StrCat("scan seq ", header.seq(), " of session \"",
                                                  header.session_id(), "\": ", status.message()));
}

}  // namespace

bool PartialScanBudget::TryTake(size_t bytes) {
  std::lock_guard<std::mutex> lock(mu_);
  if (bytes > max_bytes_ - held_) return false;
  held_ += bytes;
  return true;
}

void PartialScanBudget::Give(size_t bytes) {
  std::lock_guard<std::mutex> lock(mu_);
  held_ -= std::min(bytes, held_);
}

size_t PartialScanBudget::held() const {
  std::lock_guard<std::mutex> lock(mu_);
  return held_;
}

void ScanAssembler::GiveBack() {
  if (budget_ != nullptr && taken_ > 0) budget_->Give(taken_);
  taken_ = 0;
}

absl::Status ScanAssembler::Fail(absl::Status status) {
  status = NameScan(current_.header, status);  // empty header before chunk 0 is taken: unnamed
  in_progress_ = false;
  current_ = AssembledScan{};
  GiveBack();
  return status;
}

// Takes the scan's payload bytes from the budget before they are allocated.
absl::Status ScanAssembler::TakeBudget(size_t bytes) {
  if (budget_ == nullptr) return absl::OkStatus();
  if (!budget_->TryTake(bytes)) {
    refused_by_budget_ = true;
    return absl::ResourceExhaustedError(absl::StrCat(
        "the scans partly received on all streams fill the server's ", budget_->max_bytes(),
        " bytes for them (max_partial_scan_bytes): no room for this scan's ", bytes,
        " bytes now; retry in ", kPartialScanRetryAfterMs, " ms"));
  }
  taken_ = bytes;
  return absl::OkStatus();
}

absl::StatusOr<std::optional<AssembledScan>> ScanAssembler::Add(v1::ScanUpload& m) {
  refused_by_budget_ = false;
  if (!in_progress_) {
    if (absl::Status s = CheckFirstChunk(m, limits_); !s.ok()) {
      return Fail(m.has_header() ? NameScan(m.header(), s) : s);
    }
    if (absl::Status s = TakeBudget(m.header().payload_bytes()); !s.ok()) {
      return Fail(NameScan(m.header(), s));
    }
    in_progress_ = true;
    next_chunk_ = 0;
    chunk_count_ = m.chunk_count();
    current_.header = std::move(*m.mutable_header());
    current_.payload.clear();
    current_.payload.reserve(current_.header.payload_bytes());
  } else if (absl::Status s = CheckNextChunk(m, current_.header.seq(), next_chunk_, chunk_count_);
             !s.ok()) {
    return Fail(s);
  }
  if (m.data().empty()) {
    return Fail(
        absl::InvalidArgumentError(absl::StrCat("chunk ", m.chunk_index(), " has no data")));
  }
  if (current_.payload.size() + m.data().size() > current_.header.payload_bytes()) {
    return Fail(
        absl::InvalidArgumentError(absl::StrCat("chunks add up to more than header.payload_bytes (",
                                                current_.header.payload_bytes(), ")")));
  }
  current_.payload.append(m.data());
  ++next_chunk_;
  if (next_chunk_ < chunk_count_) return std::optional<AssembledScan>();

  in_progress_ = false;
  if (current_.payload.size() != current_.header.payload_bytes()) {
    return Fail(absl::InvalidArgumentError(
        absl::StrCat("chunks add up to ", current_.payload.size(),
                     " bytes; header.payload_bytes says ", current_.header.payload_bytes())));
  }
  const uint32_t crc = wire::PayloadCrc32(current_.payload);
  if (crc != current_.header.payload_crc32()) {
    return Fail(absl::InvalidArgumentError(
        absl::StrCat("header.payload_crc32 mismatch: header says ", current_.header.payload_crc32(),
                     ", payload has ", crc)));
  }
  AssembledScan done = std::move(current_);
  current_ = AssembledScan{};
  GiveBack();
  return std::optional<AssembledScan>(std::move(done));
}

absl::StatusOr<ValidatedScan> ValidateScan(AssembledScan scan, const engine::IngestLimits& limits) {
  const v1::ScanHeader& h = scan.header;  // validated by ScanAssembler at chunk 0
  absl::StatusOr<core::PointCloud> cloud =
      DecodePayload(scan.payload, h.encoding(), "header.encoding", "data", limits);
  if (!cloud.ok()) return cloud.status();

  ValidatedScan out;
  out.cloud = std::move(*cloud);
  storage::ScanRecord& record = out.record;
  record.map_name = h.map_id();
  record.robot_name = h.robot_id();
  record.session_name = h.session_id();
  record.seq = h.seq();
  record.stamp_ns = h.stamp_ns();
  record.sensor_kind = h.sensor_kind();
  record.odom_pose = wire::FromProto(h.odom_pose());
  record.extrinsic = h.has_extrinsic() ? wire::FromProto(h.extrinsic()) : core::Pose::Identity();
  record.own_odom_frame = h.own_odom_frame();
  record.session_fingerprint = h.session_fingerprint();
  record.codec = h.encoding().codec();
  record.codec_version = h.encoding().codec_version();
  record.point_count = h.encoding().point_count();
  record.quantization_bits = static_cast<int>(h.encoding().quantization_bits());
  record.has_intensity = h.encoding().has_intensity();
  record.payload_crc32 = h.payload_crc32();
  record.payload = std::move(scan.payload);
  return out;
}

}  // namespace hybridmap::service
