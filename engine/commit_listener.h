// A callback a committer (registration worker, hybrid scheduler) calls after each version it
// committed, so that readers waiting for new versions (WatchHub) wake at once instead of at their
// next poll. Called on the committing thread, after the transaction is durable: it must be cheap
// and must not block (WatchHub::Notify takes one mutex and records one number).
#ifndef HYBRIDMAP_ENGINE_COMMIT_LISTENER_H_
#define HYBRIDMAP_ENGINE_COMMIT_LISTENER_H_

#include <functional>
#include <string>

#include "core/tile_key.h"

namespace hybridmap::engine {

using CommitListener = std::function<void(const std::string& map_name, core::Version version)>;

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_COMMIT_LISTENER_H_
