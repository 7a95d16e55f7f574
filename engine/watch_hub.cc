#include "engine/watch_hub.h"

#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"

namespace hybridmap::engine {

WatchHub::WatchHub(LatestFn latest, size_t max_watchers, std::chrono::milliseconds poll_interval)
    : latest_(std::move(latest)), max_watchers_(max_watchers), poll_interval_(poll_interval) {
  poller_ = std::thread([this] { PollLoop(); });
}

WatchHub::~WatchHub() {
  {
    absl::MutexLock lock(&mu_);
    stopping_ = true;
  }
  poller_.join();
}

WatchHub::Subscription::~Subscription() {
  if (hub_ != nullptr) hub_->Unsubscribe(map_);
}

core::Version WatchHub::Subscription::WaitAbove(core::Version seen,
                                                std::chrono::milliseconds timeout) {
  absl::MutexLock lock(&hub_->mu_);
  const MapState& state = hub_->maps_[map_];
  const auto above = [&]() {
    return hub_->stopping_ || state.latest > seen || state.epoch != epoch_;
  };
  hub_->mu_.AwaitWithTimeout(absl::Condition(&above), absl::FromChrono(timeout));
  return state.epoch != epoch_ ? kMapDeleted : state.latest;
}

absl::StatusOr<WatchHub::Subscription> WatchHub::Subscribe(const std::string& map) {
  absl::MutexLock lock(&mu_);
  if (watchers_ >= max_watchers_) {
    return absl::ResourceExhaustedError(absl::StrCat("the server already serves ", watchers_,
                                                     " map watchers (limit ", max_watchers_,
                                                     "); cancel one or retry later"));
  }
  ++watchers_;
  MapState& state = maps_[map];
  ++state.watchers;
  return Subscription(this, map, state.epoch);
}

void WatchHub::Unsubscribe(const std::string& map) {
  absl::MutexLock lock(&mu_);
  --watchers_;
  const auto it = maps_.find(map);
  if (--it->second.watchers == 0) maps_.erase(it);
}

void WatchHub::Notify(const std::string& map, core::Version version) {
  absl::MutexLock lock(&mu_);
  const auto it = maps_.find(map);
  if (it != maps_.end() && version > it->second.latest) it->second.latest = version;
}

void WatchHub::Forget(const std::string& map) {
  absl::MutexLock lock(&mu_);
  const auto it = maps_.find(map);
  if (it == maps_.end()) return;  // nobody watches it
  ++it->second.epoch;
  it->second.latest = -1;
}

size_t WatchHub::watchers() const {
  absl::MutexLock lock(&mu_);
  return watchers_;
}

void WatchHub::PollLoop() {
  while (true) {
    std::vector<std::string> maps;
    {
      absl::MutexLock lock(&mu_);
      mu_.AwaitWithTimeout(absl::Condition(&stopping_), absl::FromChrono(poll_interval_));
      if (stopping_) return;
      for (const auto& [name, state] : maps_) maps.push_back(name);
    }
    // Outside the lock: a store read may take a while.
    for (const std::string& map : maps) {
      absl::StatusOr<core::Version> latest = latest_(map);
      if (latest.ok()) Notify(map, *latest);
    }
  }
}

}  // namespace hybridmap::engine
