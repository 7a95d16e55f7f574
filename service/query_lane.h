// QueryLane: the query RPCs' own CPU lane, below the map writer's priority.
//
// On two shared cores the readers' gRPC cost (0.14-0.27 ms of CPU per 77 KB tile) would otherwise
// take the CPU that ingest and registration need: every gRPC handler thread runs at the same
// priority, and a thread cannot lower its priority for one call and raise it again afterwards
// without CAP_SYS_NICE. So query bodies do not run on gRPC's threads: a fixed set of `threads`
// worker threads, each lowered once by `nice_increment` when it starts (lowering needs no
// privilege), runs them one call (or one step of a callback call) per thread at a time. A sync
// handler thread hands its call over and sleeps until the body has returned (it then only sends
// the trailing status); a callback handler submits its steps and returns.
//
// Admission: at most `threads` query calls execute at once; further calls wait in FIFO order
// (queued, never refused). A call cancelled (or past its deadline) while still queued is withdrawn
// without running: CANCELLED. Run blocks its caller (sync handlers); Submit queues a task and
// returns (callback handlers: the gRPC thread is not held and not woken when the task ends).
// threads = 0 runs bodies inline on the gRPC thread (no lane: every call at once, at gRPC's
// priority), as before this lane existed.
//
// Thread safety: Run, Submit and Withdraw may be called from any number of threads at once.
#ifndef HYBRIDMAP_SERVICE_QUERY_LANE_H_
#define HYBRIDMAP_SERVICE_QUERY_LANE_H_

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace hybridmap::service {

inline constexpr int kDefaultQueryThreads = 2;
inline constexpr int kDefaultQueryNiceIncrement = 10;
// The daemon's default for QueryLaneOptions::share_while_writing (docs/query.md).
inline constexpr double kDefaultQueryShareWhileWriting = 0.1;
inline constexpr int kMaxQueryThreads = 64;
inline constexpr char kQueryLaneThreadName[] = "hm-query-lane";  // at most 15 characters

struct QueryLaneOptions {
  int threads = kDefaultQueryThreads;               // 0: no lane, bodies run inline
  int nice_increment = kDefaultQueryNiceIncrement;  // 0..19, added to the daemon's nice
  // Whether the map writer is busy now (engine::WriterActivity::Busy); empty: never. Called often,
  // from any thread, under the lane's lock: must be cheap and must not block.
  std::function<bool()> writer_busy;
  // TakeInline (the callback handlers' steps): while the writer is idle and no task is queued, the
  // caller runs its step inline on its own (gRPC's) thread instead of handing it to a lane thread,
  // saving the hand-off (a wake-up and a context switch per step). Run (sync handlers) always
  // uses the lane threads.
  bool inline_when_idle = false;
  // While the writer is busy, the lane threads together run tasks for at most this share of one
  // core's time (their own CPU time, CLOCK_THREAD_CPUTIME_ID, against a token bucket refilled at
  // this rate); a thread waits for the bucket before it starts the next task. >= 1: no budget.
  double share_while_writing = 1.0;
};

struct QueryLaneStats {
  uint64_t executed = 0;      // bodies run to completion
  uint64_t withdrawn = 0;     // calls cancelled while queued
  int running = 0;            // bodies executing now
  int queued = 0;             // calls waiting now
  int peak_running = 0;       // most bodies ever executing at once
  uint64_t inlined = 0;       // of `executed`: submitted tasks run inline (inline_when_idle)
  uint64_t budget_waits = 0;  // times a lane thread waited for the budget (share_while_writing)
};

class QueryLane {
 public:
  explicit QueryLane(const QueryLaneOptions& options);
  // Runs the calls already queued, then stops the threads.
  ~QueryLane();
  QueryLane(const QueryLane&) = delete;
  QueryLane& operator=(const QueryLane&) = delete;

  // Runs `body` on a lane thread once the calls queued before it have started, and returns its
  // status; blocks the caller until then. `cancelled` (may be empty) is polled while the call is
  // queued: once it returns true the call is withdrawn (CANCELLED) and `body` never runs.
  grpc::Status Run(const std::function<bool()>& cancelled,
                   const std::function<grpc::Status()>& body);
  // The same for the gRPC call `context`.
  grpc::Status Run(grpc::ServerContext* context, const std::function<grpc::Status()>& body) {
    return Run([context] { return context->IsCancelled(); }, body);
  }

  // The non-blocking form, for callback (reactor) handlers: queues `task` to run on a lane thread
  // under the same admission (FIFO, at most `threads` at once) and returns at once. Without
  // threads, `task` runs right here before Submit returns. The ticket lets the caller withdraw the
  // task while it is still queued (e.g. from ServerReactor::OnCancel).
  class Ticket;
  std::shared_ptr<Ticket> Submit(std::function<void()> task);
  // True when the caller should run its next step itself, now, instead of submitting it: without
  // threads, or with inline_when_idle while nothing is queued and the writer is idle (the step is
  // then counted as executed and inlined). Never blocks.
  bool TakeInline();
  // True when `ticket`'s task was still queued: it is removed and never runs (counted as
  // withdrawn). False when it has started or finished (or ran inline).
  bool Withdraw(const std::shared_ptr<Ticket>& ticket);

  QueryLaneStats stats() const;
  // The lane's threads (0: bodies run inline).
  int threads() const { return static_cast<int>(threads_.size()); }
  // The nice value the lane threads run at (after the increment); the daemon's own without a lane
  // or when lowering failed.
  int thread_nice() const;

 private:
  using Job = Ticket;
  // Queues `job` (under mu_) and wakes a lane thread.
  void EnqueueLocked(const std::shared_ptr<Job>& job);
  void Loop();
  bool Budgeted() const { return options_.share_while_writing < 1.0 && options_.writer_busy; }
  // Under mu_: how long the next task must wait for the budget (zero: it may start now).
  std::chrono::nanoseconds BudgetWaitLocked();

  const QueryLaneOptions options_;
  mutable std::mutex mu_;
  std::condition_variable work_;  // lane threads: a job was queued or stopping_
  std::condition_variable done_;  // callers: a job finished
  std::deque<std::shared_ptr<Job>> queue_;
  bool stopping_ = false;
  QueryLaneStats stats_;
  int thread_nice_ = 0;
  // The budget while the writer is busy: CPU nanoseconds the lane may still spend (negative: in
  // debt), refilled at share_while_writing per wall-clock nanosecond up to kBudgetBurst.
  int64_t budget_ns_ = 0;
  std::chrono::steady_clock::time_point budget_refilled_;
  bool budget_full_ = true;  // the writer was idle at the last check: the bucket is full
  std::vector<std::thread> threads_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_QUERY_LANE_H_
