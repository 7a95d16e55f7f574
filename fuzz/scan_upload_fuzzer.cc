// An upload stream as the server takes it apart: ScanUpload messages (what gRPC hands the
// handler after protobuf parsing) through service::ScanAssembler (chunk order, header checks,
// sizes, CRC), and every complete scan through service::ValidateScan.
//
// Input: records of a 2-byte little-endian length and that many bytes of a serialised
// ScanUpload; bytes that do not parse as one are skipped, as the transport refuses them.
#include <cstddef>
#include <cstdint>
#include <string>

#include "engine/ingest_limits.h"
#include "hybridmap/v1/ingest.pb.h"
#include "service/scan_intake.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // Smaller caps than the server's defaults (same checks), so that one input stays fast.
  hybridmap::engine::IngestLimits limits;
  limits.max_points_per_scan = 200'000;
  limits.max_scan_bytes = size_t{1} << 20;
  hybridmap::service::ScanAssembler assembler(limits);
  size_t at = 0;
  while (at + 2 <= size) {
    const size_t length = data[at] | (size_t{data[at + 1]} << 8);
    at += 2;
    if (length > size - at) break;
    hybridmap::v1::ScanUpload message;
    const bool parsed = message.ParseFromArray(data + at, static_cast<int>(length));
    at += length;
    if (!parsed) continue;
    auto added = assembler.Add(message);
    if (!added.ok() || !added->has_value()) continue;
    if (assembler.in_progress()) __builtin_trap();  // a complete scan ends the scan in progress
    auto scan = hybridmap::service::ValidateScan(std::move(**added), limits);
    if (scan.ok() && scan->cloud.size() != scan->record.point_count) __builtin_trap();
  }
  return 0;
}
