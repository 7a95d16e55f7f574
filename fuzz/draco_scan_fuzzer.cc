// An uploaded scan payload, as the server checks and decodes it (service::ValidateScan: the Draco
// header, then Draco's decoder, then the decoded cloud against the header). The header claims
// what the payload's own Draco header says, so that every input reaches the decoder.
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/draco_codec.h"
#include "engine/ingest_limits.h"
#include "service/scan_intake.h"

namespace {

hybridmap::service::AssembledScan ScanClaimingItsPayload(
    std::string payload, const hybridmap::engine::IngestLimits& limits) {
  hybridmap::service::AssembledScan scan;
  auto* encoding = scan.header.mutable_encoding();
  encoding->set_codec(hybridmap::core::kDracoCodecName);
  encoding->set_codec_version("2.2");
  encoding->set_quantization_bits(14);
  hybridmap::core::DracoDecodeLimits draco_limits;
  draco_limits.max_points = limits.max_points_per_scan;
  draco_limits.max_bytes = limits.max_scan_bytes;
  if (auto header = hybridmap::core::InspectDraco(payload, draco_limits); header.ok()) {
    encoding->set_codec_version(header->Version());
    encoding->set_point_count(header->num_points);
  }
  // The last byte's low bit says whether the header claims intensity (both answers are checked).
  encoding->set_has_intensity(!payload.empty() && (payload.back() & 1) != 0);
  scan.payload = std::move(payload);
  return scan;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // The server's defaults, with a smaller point cap so that one input stays fast.
  hybridmap::engine::IngestLimits limits;
  limits.max_points_per_scan = 200'000;
  std::string payload(reinterpret_cast<const char*>(data), size);
  auto scan =
      hybridmap::service::ValidateScan(ScanClaimingItsPayload(std::move(payload), limits), limits);
  if (scan.ok() && scan->cloud.size() != scan->record.point_count) __builtin_trap();
  return 0;
}
