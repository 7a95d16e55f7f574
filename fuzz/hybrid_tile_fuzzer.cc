// A stored or sent hybrid-layer tile part (core/hybrid_codec.h): the header check and the decoder,
// into an empty map and into one that already holds what the part decoded to (the merge path of
// plane fragments, and the duplicate checks of the other layers).
#include <cstddef>
#include <cstdint>

#include "absl/strings/string_view.h"
#include "core/hybrid_codec.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const absl::string_view payload(reinterpret_cast<const char*>(data), size);
  hybridmap::core::HybridDecodeLimits limits;
  limits.max_points_per_record = 200'000;  // smaller than the default, so one input stays fast
  (void)hybridmap::core::InspectHybridPayload(payload, limits);
  hybridmap::core::HybridMap map;
  if (!hybridmap::core::DecodeHybridPayload(payload, limits, &map).ok()) return 0;
  const hybridmap::core::HybridMap before = map;
  if (!hybridmap::core::DecodeHybridPayload(payload, limits, &map).ok()) {
    // "On error `map` is unchanged" (hybrid_codec.h).
    if (map.planes.size() != before.planes.size() || map.objects.size() != before.objects.size() ||
        map.meshes.size() != before.meshes.size() ||
        map.clusters.size() != before.clusters.size()) {
      __builtin_trap();
    }
  }
  return 0;
}
