// Wakes WatchMap streams when a map gets a new version.
//
// The hub keeps no events: it only knows the latest version of each watched map. A watcher
// waits until the latest version passes the one it has sent, then reads the versions in between
// from the store itself, at its own pace. So a slow watcher only falls behind; it never holds back
// the writer and costs the server one small record, however far behind it is.
//
// Versions reach the hub two ways: Notify(), which the daemon's committers call after each commit
// (map worker, hybrid scheduler: engine/commit_listener.h), and a poller thread that reads
// the latest version of every watched map each `poll_interval` (a commit by another process on the
// same database is seen at most one interval late).
//
// Thread safety: every method may be called from any thread. The destructor stops the poller
// and wakes every waiter.
#ifndef HYBRIDMAP_ENGINE_WATCH_HUB_H_
#define HYBRIDMAP_ENGINE_WATCH_HUB_H_

#include <chrono>
#include <cstddef>
#include <functional>
#include <map>
#include <string>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "core/tile_key.h"

namespace hybridmap::engine {

inline constexpr std::chrono::milliseconds kDefaultWatchPollInterval{20};

class WatchHub {
 public:
  // Reads the latest committed version of a map (called from the poller thread only).
  using LatestFn = std::function<absl::StatusOr<core::Version>(const std::string& map)>;

  WatchHub(LatestFn latest, size_t max_watchers,
           std::chrono::milliseconds poll_interval = kDefaultWatchPollInterval);
  ~WatchHub();
  WatchHub(const WatchHub&) = delete;
  WatchHub& operator=(const WatchHub&) = delete;

  // What WaitAbove returns once the map was deleted (Forget) after the watcher subscribed.
  static constexpr core::Version kMapDeleted = -2;

  // A registered watcher of one map; unregisters when destroyed.
  class Subscription {
   public:
    Subscription(WatchHub* hub, std::string map, uint64_t epoch)
        : hub_(hub), map_(std::move(map)), epoch_(epoch) {}
    ~Subscription();
    Subscription(Subscription&& other) noexcept
        : hub_(other.hub_), map_(std::move(other.map_)), epoch_(other.epoch_) {
      other.hub_ = nullptr;
    }
    Subscription(const Subscription&) = delete;
    Subscription& operator=(const Subscription&) = delete;
    Subscription& operator=(Subscription&&) = delete;

    // Blocks until the map's latest known version is above `seen`, the hub stops, the map is
    // deleted, or `timeout` passes; returns the latest known version (<= seen when it timed
    // out), or kMapDeleted.
    core::Version WaitAbove(core::Version seen, std::chrono::milliseconds timeout);

   private:
    WatchHub* hub_;
    std::string map_;
    uint64_t epoch_;  // the map's deletions when it subscribed
  };

  // RESOURCE_EXHAUSTED when max_watchers are registered already.
  absl::StatusOr<Subscription> Subscribe(const std::string& map);
  // Records that `map` reached `version` and wakes its watchers.
  void Notify(const std::string& map, core::Version version);
  // `map` was deleted: its watchers wake (and find it gone when they read the store), and its
  // latest version is read again (a map made again under the name starts at version 0).
  void Forget(const std::string& map);
  size_t watchers() const;

 private:
  struct MapState {
    size_t watchers = 0;
    core::Version latest = -1;  // -1: not read yet
    uint64_t epoch = 0;         // deletions (Forget) while it had watchers
  };
  void Unsubscribe(const std::string& map);
  void PollLoop();

  const LatestFn latest_;
  const size_t max_watchers_;
  const std::chrono::milliseconds poll_interval_;
  mutable absl::Mutex mu_;
  std::map<std::string, MapState> maps_ ABSL_GUARDED_BY(mu_);
  size_t watchers_ ABSL_GUARDED_BY(mu_) = 0;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::thread poller_;
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_WATCH_HUB_H_
