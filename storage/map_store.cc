#include "storage/map_store.h"

#include <algorithm>
#include <iterator>

#include "core/content_hash.h"

namespace hybridmap::storage {

bool IsRegistrationMethod(const std::string& method) {
  return std::find(std::begin(kRegistrationMethods), std::end(kRegistrationMethods), method) !=
         std::end(kRegistrationMethods);
}

const char* RegistrationStatusName(RegistrationStatus status) {
  switch (status) {
    case RegistrationStatus::kPending:
      return "pending";
    case RegistrationStatus::kRegistered:
      return "registered";
    case RegistrationStatus::kUnregistered:
      return "unregistered";
  }
  return "unknown";
}

uint64_t TileContentHash(const std::vector<TilePart>& parts) {
  uint64_t hash = core::kFnv1a64Offset;
  for (const TilePart& part : parts) hash = core::Fnv1a64(part.payload, hash);
  return hash;
}

}  // namespace hybridmap::storage
