#include "service/stream_watchdog.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <string>

namespace hybridmap::service {
namespace {

constexpr std::chrono::milliseconds kMinCheckInterval{10};
constexpr std::chrono::milliseconds kMaxCheckInterval{1000};

// A quarter of the shorter limit that is on, within the bounds above.
std::chrono::milliseconds CheckInterval(std::chrono::milliseconds a, std::chrono::milliseconds b) {
  std::chrono::milliseconds shortest = kMaxCheckInterval * 4;
  for (std::chrono::milliseconds limit : {a, b}) {
    if (limit.count() > 0) shortest = std::min(shortest, limit);
  }
  return std::clamp(shortest / 4, kMinCheckInterval, kMaxCheckInterval);
}

}  // namespace

StreamWatchdog::StreamWatchdog(std::chrono::milliseconds idle,
                               std::chrono::milliseconds partial_idle)
    : idle_(idle), partial_idle_(partial_idle) {
  if (idle_.count() > 0 || partial_idle_.count() > 0) thread_ = std::thread([this] { Run(); });
}

StreamWatchdog::~StreamWatchdog() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  stop_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void StreamWatchdog::Run() {
  const std::chrono::milliseconds interval = CheckInterval(idle_, partial_idle_);
  std::unique_lock<std::mutex> lock(mu_);
  while (!stop_.wait_for(lock, interval, [&] { return stopping_; })) {
    CancelIdle(std::chrono::steady_clock::now());
  }
}

void StreamWatchdog::CancelIdle(std::chrono::steady_clock::time_point now) {
  for (auto& [id, e] : streams_) {
    if (!e.reading || e.cancelled) continue;
    std::chrono::milliseconds limit = idle_;  // the shorter of the two for a partial scan
    if (e.partial && partial_idle_.count() > 0 && (limit.count() <= 0 || partial_idle_ < limit)) {
      limit = partial_idle_;
    }
    if (limit.count() <= 0 || now - e.since < limit) continue;
    e.cancelled = true;
    spdlog::warn(
        "{}: upload stream sent nothing for {} ms{}; ended (cancelled)", e.context->peer(),
        limit.count(),
        e.partial ? " in the middle of a scan (partial_scan_idle_ms)" : " (upload_idle_ms)");
    e.context->TryCancel();
  }
}

StreamWatchdog::Watch::Watch(StreamWatchdog* watchdog, grpc::ServerContext* context)
    : watchdog_(*watchdog), id_([&] {
        std::lock_guard<std::mutex> lock(watchdog->mu_);
        const uint64_t id = watchdog->next_id_++;
        watchdog->streams_[id].context = context;
        return id;
      }()) {}

StreamWatchdog::Watch::~Watch() {
  std::lock_guard<std::mutex> lock(watchdog_.mu_);
  watchdog_.streams_.erase(id_);
}

void StreamWatchdog::Watch::BeginRead(bool partial) {
  std::lock_guard<std::mutex> lock(watchdog_.mu_);
  Entry& e = watchdog_.streams_[id_];
  e.reading = true;
  e.partial = partial;
  e.since = std::chrono::steady_clock::now();
}

void StreamWatchdog::Watch::EndRead() {
  std::lock_guard<std::mutex> lock(watchdog_.mu_);
  watchdog_.streams_[id_].reading = false;
}

bool StreamWatchdog::Watch::cancelled() const {
  std::lock_guard<std::mutex> lock(watchdog_.mu_);
  return watchdog_.streams_[id_].cancelled;
}

}  // namespace hybridmap::service
