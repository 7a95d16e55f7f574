// The names a client gives things (maps, robots, models, classes, sessions): which characters and
// how many. One rule for every RPC that takes a name, so the store never holds one it cannot
// echo back in an error message or a file name.
#ifndef HYBRIDMAP_ENGINE_NAMES_H_
#define HYBRIDMAP_ENGINE_NAMES_H_

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace hybridmap::engine {

// 1..64 characters of [A-Za-z0-9_.-] (maps, robots, models, classes). INVALID_ARGUMENT naming
// `field` otherwise.
absl::Status ValidateName(absl::string_view value, absl::string_view field);
// 1..128 characters of [A-Za-z0-9_.:/-] (sessions).
absl::Status ValidateSessionId(absl::string_view value, absl::string_view field);

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_NAMES_H_
