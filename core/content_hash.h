// FNV-1a 64: the content hash stored beside every tile (see docs/storage.md). Not cryptographic;
// it detects changed or damaged payloads and lets clients compare tiles without fetching them.
#ifndef HYBRIDMAP_CORE_CONTENT_HASH_H_
#define HYBRIDMAP_CORE_CONTENT_HASH_H_

#include <cstdint>

#include "absl/strings/string_view.h"

namespace hybridmap::core {

inline constexpr uint64_t kFnv1a64Offset = 14695981039346656037ull;
inline constexpr uint64_t kFnv1a64Prime = 1099511628211ull;

// Continues the hash `state` over `bytes`; hashing a concatenation equals chaining the pieces:
// Fnv1a64(b, Fnv1a64(a)) == Fnv1a64(a + b).
inline uint64_t Fnv1a64(absl::string_view bytes, uint64_t state = kFnv1a64Offset) {
  for (const char c : bytes) {
    state ^= static_cast<uint8_t>(c);
    state *= kFnv1a64Prime;
  }
  return state;
}

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_CONTENT_HASH_H_
