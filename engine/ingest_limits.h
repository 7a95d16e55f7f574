// Hard limits of the ingest path. Defaults are named constants; hybridmapd's config can lower or
// raise them within the bounds documented in docs/api.md.
#ifndef HYBRIDMAP_ENGINE_INGEST_LIMITS_H_
#define HYBRIDMAP_ENGINE_INGEST_LIMITS_H_

#include <cstddef>
#include <cstdint>

namespace hybridmap::engine {

// No gRPC message may exceed this (enforced by the transport: RESOURCE_EXHAUSTED).
inline constexpr size_t kMaxMessageBytes = size_t{4} << 20;
// Clients split payloads into chunks of at most this size.
inline constexpr size_t kChunkBytes = size_t{1} << 20;

inline constexpr uint32_t kDefaultMaxPointsPerScan = 5'000'000;
inline constexpr size_t kDefaultMaxScanBytes = size_t{64} << 20;
// The payload bytes of partly received scans the server holds at once, over all streams (each
// scan's header.payload_bytes from its first chunk to its last): what stalled clients can pin.
inline constexpr size_t kDefaultMaxPartialScanBytes = size_t{256} << 20;
// An upload stream is ended (cancelled) when the server has waited this long for its next message,
// or the shorter partial-scan limit while one of its scans is partly received. 0: never.
inline constexpr int64_t kDefaultUploadIdleMs = 120'000;
inline constexpr int64_t kDefaultPartialScanIdleMs = 30'000;

struct IngestLimits {
  uint32_t max_points_per_scan = kDefaultMaxPointsPerScan;
  size_t max_scan_bytes = kDefaultMaxScanBytes;
  size_t max_partial_scan_bytes = kDefaultMaxPartialScanBytes;  // at least max_scan_bytes
  int64_t upload_idle_ms = kDefaultUploadIdleMs;
  int64_t partial_scan_idle_ms = kDefaultPartialScanIdleMs;
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_INGEST_LIMITS_H_
