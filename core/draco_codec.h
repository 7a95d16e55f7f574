// Draco point-cloud codec: the one place where Draco's API and its StatusOr are touched.
//
// Thread safety: every function is reentrant; nothing is shared between calls.
#ifndef HYBRIDMAP_CORE_DRACO_CODEC_H_
#define HYBRIDMAP_CORE_DRACO_CODEC_H_

#include <cstddef>
#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/point_cloud.h"

namespace hybridmap::core {

inline constexpr char kDracoCodecName[] = "draco";

struct DracoEncodeOptions {
  // Position quantisation, 1..30 bits per axis over the cloud's largest extent.
  int quantization_bits = 14;
  // Intensity quantisation, 1..30 bits (used only when the cloud has intensity).
  int intensity_quantization_bits = 10;
  // 0 (fastest) .. 10 (smallest). Draco's speed = 10 - level.
  int compression_level = 7;
  // Sequential encoding keeps the point order (needed for organised clouds); otherwise the
  // kd-tree coder reorders points and compresses better.
  bool preserve_order = false;
};

// An encoded cloud with everything a receiver needs to know about it.
struct EncodedCloud {
  std::string bytes;
  std::string codec = kDracoCodecName;
  std::string codec_version;  // bitstream "MAJOR.MINOR" from the Draco header
  uint32_t point_count = 0;
  int quantization_bits = 0;
  bool has_intensity = false;
};

// Hard limits applied before Draco allocates anything.
struct DracoDecodeLimits {
  uint32_t max_points = 5'000'000;      // per scan
  size_t max_bytes = size_t{64} << 20;  // encoded size
  // A payload may not claim more points than its bytes can hold: at least one bit per point
  // (kd-tree coding of dense quantised scans stays far above that).
  uint32_t max_points_per_byte = 8;
};

// What the first bytes of a Draco point-cloud payload say about it.
struct DracoHeader {
  int version_major = 0;
  int version_minor = 0;
  bool sequential = false;  // sequential (order preserved) vs kd-tree
  uint32_t num_points = 0;  // as claimed by the payload
  std::string Version() const;
};

// Parses and checks the Draco header without decoding: magic, version, point cloud geometry,
// no metadata, claimed point count within limits and plausible for the byte size.
// INVALID_ARGUMENT for malformed payloads, RESOURCE_EXHAUSTED when a limit is exceeded.
absl::StatusOr<DracoHeader> InspectDraco(absl::string_view bytes, const DracoDecodeLimits& limits);

// Encodes positions (and intensity when present). INVALID_ARGUMENT for empty clouds, non-finite
// points, intensity of the wrong length or options out of range.
absl::StatusOr<EncodedCloud> EncodeDraco(const PointCloud& cloud,
                                         const DracoEncodeOptions& options);

// Inspects, then decodes. Refuses payloads with attributes other than one float3 POSITION and at
// most one float1 GENERIC (intensity), and payloads that decode to non-finite coordinates.
absl::StatusOr<PointCloud> DecodeDraco(absl::string_view bytes, const DracoDecodeLimits& limits);

// Bounds of DecodeDracoIsolated's child process.
inline constexpr int kDracoDecodeTimeoutMs = 30'000;
inline constexpr size_t kDracoDecodeBaseBudgetBytes = size_t{256} << 20;
inline constexpr size_t kDracoDecodeBudgetBytesPerPoint = 128;

// As DecodeDraco (the same checks, the same answers), with Draco's decoder run in a child process
// (core/isolated_call.h) bounded by kDracoDecodeTimeoutMs and an address-space budget of
// kDracoDecodeBaseBudgetBytes + kDracoDecodeBudgetBytesPerPoint per claimed point. For payloads
// from clients: Draco 1.5.5's decoder crashes on crafted payloads (google/draco issues
// 1100-1105) and fuzz_draco_scan found a 64-byte one that makes it ask for 13.5 GB. A crash, an
// exhausted budget or a timeout is INVALID_ARGUMENT ("Draco's decoder crashed ... on this
// payload"); nothing of it reaches the caller. Costs a fork (a few ms in a large process).
absl::StatusOr<PointCloud> DecodeDracoIsolated(absl::string_view bytes,
                                               const DracoDecodeLimits& limits);

// The largest error a decoded coordinate may have for a cloud of the given largest extent.
double DracoQuantizationBound(double largest_extent_m, int quantization_bits);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_DRACO_CODEC_H_
