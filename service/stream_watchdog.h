// Ends upload streams that leave the server waiting: a stream whose handler has waited in Read
// longer than `idle` for its next message, or longer than `partial_idle` while one of its scans is
// partly received (its bytes held: service/scan_intake.h PartialScanBudget), is cancelled
// (grpc::ServerContext::TryCancel; the client sees CANCELLED), its handler returns and what it
// held is freed. Time the handler spends elsewhere (storing, waiting for the registration queue:
// flow control) is never idle. One thread for all streams, checking every quarter of the
// shorter limit (10 ms .. 1 s). A limit of 0 is off.
//
// Thread safety: Watch's methods are called by its stream's handler thread; Add from any thread.
#ifndef HYBRIDMAP_SERVICE_STREAM_WATCHDOG_H_
#define HYBRIDMAP_SERVICE_STREAM_WATCHDOG_H_

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <thread>

#include "absl/base/thread_annotations.h"

namespace hybridmap::service {

class StreamWatchdog {
 public:
  StreamWatchdog(std::chrono::milliseconds idle, std::chrono::milliseconds partial_idle);
  ~StreamWatchdog();  // joins its thread
  StreamWatchdog(const StreamWatchdog&) = delete;
  StreamWatchdog& operator=(const StreamWatchdog&) = delete;

  // One stream under watch, from its construction to its destruction.
  class Watch {
   public:
    Watch(StreamWatchdog* watchdog, grpc::ServerContext* context);
    ~Watch();
    Watch(const Watch&) = delete;
    Watch& operator=(const Watch&) = delete;
    // The handler waits for the next message from now (`partial`: a scan is partly received).
    void BeginRead(bool partial);
    void EndRead();
    // True once the watchdog cancelled the stream.
    bool cancelled() const;

   private:
    StreamWatchdog& watchdog_;
    const uint64_t id_;
  };

 private:
  struct Entry {
    grpc::ServerContext* context = nullptr;
    bool reading = false;
    bool partial = false;
    bool cancelled = false;
    std::chrono::steady_clock::time_point since;
  };
  void Run();
  void CancelIdle(std::chrono::steady_clock::time_point now) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const std::chrono::milliseconds idle_;
  const std::chrono::milliseconds partial_idle_;
  mutable std::mutex mu_;
  std::condition_variable stop_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  uint64_t next_id_ ABSL_GUARDED_BY(mu_) = 0;
  std::map<uint64_t, Entry> streams_ ABSL_GUARDED_BY(mu_);
  std::thread thread_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_STREAM_WATCHDOG_H_
