#include "service/query_lane.h"

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <ctime>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "engine/writer_activity.h"

namespace hybridmap::service {
namespace {

QueryLaneOptions LaneOptions(int threads, int nice_increment) {
  QueryLaneOptions options;
  options.threads = threads;
  options.nice_increment = nice_increment;
  return options;
}

int ThreadNice() { return getpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid))); }

// A gate bodies wait at until the test opens it; counts the bodies inside at once.
class Gate {
 public:
  void Enter() {
    std::unique_lock<std::mutex> lock(mu_);
    ++inside_;
    peak_ = std::max(peak_, inside_);
    changed_.notify_all();
    changed_.wait(lock, [&] { return open_; });
    --inside_;
  }
  void Open() {
    std::lock_guard<std::mutex> lock(mu_);
    open_ = true;
    changed_.notify_all();
  }
  // Waits until `n` bodies are inside; false after 10 s.
  bool WaitInside(int n) {
    std::unique_lock<std::mutex> lock(mu_);
    return changed_.wait_for(lock, std::chrono::seconds(10), [&] { return inside_ >= n; });
  }
  int peak() {
    std::lock_guard<std::mutex> lock(mu_);
    return peak_;
  }

 private:
  std::mutex mu_;
  std::condition_variable changed_;
  bool open_ = false;
  int inside_ = 0, peak_ = 0;
};

// Where one call's body ran: its thread and that thread's nice value.
struct BodyThread {
  grpc::Status status;
  std::thread::id thread;
  int nice = 0;
};

BodyThread RunOnce(QueryLane& lane) {
  BodyThread body;
  body.status = lane.Run(std::function<bool()>(), [&] {
    body.thread = std::this_thread::get_id();
    body.nice = ThreadNice();
    return grpc::Status::OK;
  });
  return body;
}

// Waits until `lane` has `n` calls queued; false after 10 s.
bool WaitQueued(const QueryLane& lane, int n) {
  for (int i = 0; i < 1000; ++i) {
    if (lane.stats().queued >= n) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

TEST(QueryLaneTest, AtMostThreadsBodiesRunAtOnceAndEveryCallGetsItsOwnStatus) {
  QueryLane lane(LaneOptions(2, 0));
  Gate gate;
  constexpr int kCalls = 6;
  std::vector<grpc::Status> results(kCalls);
  std::vector<std::thread> callers;
  for (int i = 0; i < kCalls; ++i) {
    callers.emplace_back([&, i] {
      results[static_cast<size_t>(i)] = lane.Run(std::function<bool()>(), [&, i] {
        gate.Enter();
        return grpc::Status(grpc::StatusCode::NOT_FOUND, "call " + std::to_string(i));
      });
    });
  }
  ASSERT_TRUE(gate.WaitInside(2));
  ASSERT_TRUE(WaitQueued(lane, kCalls - 2));  // the others wait, none is refused
  EXPECT_EQ(lane.stats().running, 2);
  gate.Open();
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(gate.peak(), 2);
  for (int i = 0; i < kCalls; ++i) {
    EXPECT_EQ(results[static_cast<size_t>(i)].error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(results[static_cast<size_t>(i)].error_message(), "call " + std::to_string(i));
  }
  const QueryLaneStats stats = lane.stats();
  EXPECT_EQ(stats.executed, static_cast<uint64_t>(kCalls));
  EXPECT_EQ(stats.peak_running, 2);
  EXPECT_EQ(stats.queued, 0);
  EXPECT_EQ(stats.running, 0);
}

TEST(QueryLaneTest, QueuedCallsRunInArrivalOrder) {
  QueryLane lane(LaneOptions(1, 0));
  Gate gate;
  std::mutex mu;
  std::vector<int> order;
  std::vector<std::thread> callers;
  callers.emplace_back([&] {
    lane.Run(std::function<bool()>(), [&] {
      gate.Enter();
      return grpc::Status::OK;
    });
  });
  ASSERT_TRUE(gate.WaitInside(1));
  for (int i = 1; i <= 4; ++i) {
    callers.emplace_back([&, i] {
      lane.Run(std::function<bool()>(), [&, i] {
        std::lock_guard<std::mutex> lock(mu);
        order.push_back(i);
        return grpc::Status::OK;
      });
    });
    ASSERT_TRUE(WaitQueued(lane, i));  // queued before the next one arrives
  }
  gate.Open();
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(order, (std::vector<int>{1, 2, 3, 4}));
}

TEST(QueryLaneTest, ACallCancelledWhileQueuedIsWithdrawnWithoutRunning) {
  QueryLane lane(LaneOptions(1, 0));
  Gate gate;
  std::thread first([&] {
    lane.Run(std::function<bool()>(), [&] {
      gate.Enter();
      return grpc::Status::OK;
    });
  });
  ASSERT_TRUE(gate.WaitInside(1));
  std::atomic<bool> cancel{false};
  std::atomic<bool> ran{false};
  grpc::Status second;
  std::thread waiter([&] {
    second = lane.Run([&] { return cancel.load(); },
                      [&] {
                        ran = true;
                        return grpc::Status::OK;
                      });
  });
  ASSERT_TRUE(WaitQueued(lane, 1));
  cancel = true;
  waiter.join();  // returns while the lane's only thread is still busy with the first call
  EXPECT_EQ(second.error_code(), grpc::StatusCode::CANCELLED);
  EXPECT_EQ(lane.stats().withdrawn, 1u);
  EXPECT_EQ(lane.stats().queued, 0);
  gate.Open();
  first.join();
  EXPECT_FALSE(ran.load());
  EXPECT_EQ(lane.stats().executed, 1u);
}

TEST(QueryLaneTest, BodiesRunOnLaneThreadsBelowTheCallersPriority) {
  const int caller_nice = ThreadNice();
  if (caller_nice > 19 - 5) GTEST_SKIP() << "already at nice " << caller_nice;
  QueryLane lane(LaneOptions(2, 5));
  const BodyThread body = RunOnce(lane);
  ASSERT_TRUE(body.status.ok());
  EXPECT_NE(body.thread, std::this_thread::get_id());
  EXPECT_EQ(body.nice, caller_nice + 5);
  EXPECT_EQ(lane.thread_nice(), caller_nice + 5);
  EXPECT_EQ(ThreadNice(), caller_nice);  // the caller's own priority is untouched
}

TEST(QueryLaneTest, WithoutThreadsBodiesRunInlineAllAtOnce) {
  QueryLane lane(LaneOptions(0, 10));
  const int caller_nice = ThreadNice();
  const BodyThread body = RunOnce(lane);
  ASSERT_TRUE(body.status.ok());
  EXPECT_EQ(body.thread, std::this_thread::get_id());
  EXPECT_EQ(body.nice, caller_nice);
  Gate gate;
  std::vector<std::thread> callers;
  for (int i = 0; i < 4; ++i) {
    callers.emplace_back([&] {
      lane.Run(std::function<bool()>(), [&] {
        gate.Enter();
        return grpc::Status::OK;
      });
    });
  }
  EXPECT_TRUE(gate.WaitInside(4));  // no admission limit without a lane
  gate.Open();
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(gate.peak(), 4);
}

// Submit (the callback handlers' form) returns at once; its tasks share Run's admission (at most
// `threads` at once with Run's bodies, FIFO) and run on the lane threads at the lane's priority.
TEST(QueryLaneTest, SubmittedTasksShareTheAdmissionAndReturnAtOnce) {
  const int caller_nice = ThreadNice();
  if (caller_nice > 19 - 3) GTEST_SKIP() << "already at nice " << caller_nice;
  QueryLane lane(LaneOptions(2, 3));
  Gate gate;
  std::mutex mu;
  std::vector<int> order;
  std::vector<int> nices;
  std::thread blocker([&] {
    lane.Run(std::function<bool()>(), [&] {
      gate.Enter();
      return grpc::Status::OK;
    });
  });
  ASSERT_TRUE(gate.WaitInside(1));
  std::vector<std::shared_ptr<QueryLane::Ticket>> tickets;
  tickets.push_back(lane.Submit([&] { gate.Enter(); }));  // takes the second thread
  ASSERT_TRUE(gate.WaitInside(2));
  for (int i = 1; i <= 3; ++i) {  // none of these blocks the caller although no thread is free
    tickets.push_back(lane.Submit([&, i] {
      std::lock_guard<std::mutex> lock(mu);
      order.push_back(i);
      nices.push_back(ThreadNice());
    }));
  }
  EXPECT_EQ(lane.stats().queued, 3);
  EXPECT_EQ(lane.stats().running, 2);
  EXPECT_FALSE(lane.Withdraw(tickets[0]));  // already running
  gate.Open();
  blocker.join();
  for (int i = 0; i < 1000 && lane.stats().executed < 5; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(lane.stats().executed, 5u);
  EXPECT_EQ(gate.peak(), 2);
  std::lock_guard<std::mutex> lock(mu);
  std::sort(order.begin(), order.end());  // two threads: started in order, may finish out of it
  EXPECT_EQ(order, (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(nices, (std::vector<int>(3, caller_nice + 3)));
  EXPECT_FALSE(lane.Withdraw(tickets[3]));  // finished
}

// A submitted task withdrawn while queued never runs; the others still do, in arrival order.
TEST(QueryLaneTest, ASubmittedTaskWithdrawnWhileQueuedNeverRuns) {
  QueryLane lane(LaneOptions(1, 0));
  Gate gate;
  std::mutex mu;
  std::vector<int> order;
  auto record = [&](int i) {
    std::lock_guard<std::mutex> lock(mu);
    order.push_back(i);
  };
  lane.Submit([&] { gate.Enter(); });
  ASSERT_TRUE(gate.WaitInside(1));
  const auto first = lane.Submit([&] { record(1); });
  const auto withdrawn = lane.Submit([&] { record(100); });
  const auto last = lane.Submit([&] { record(3); });
  EXPECT_TRUE(lane.Withdraw(withdrawn));
  EXPECT_FALSE(lane.Withdraw(withdrawn));  // only once
  EXPECT_FALSE(lane.Withdraw(nullptr));
  EXPECT_EQ(lane.stats().withdrawn, 1u);
  EXPECT_EQ(lane.stats().queued, 2);
  gate.Open();
  for (int i = 0; i < 1000 && lane.stats().executed < 3; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(lane.stats().executed, 3u);
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(order, (std::vector<int>{1, 3}));
  EXPECT_FALSE(lane.Withdraw(last));
}

// Without threads a submitted task runs on the caller's thread before Submit returns.
TEST(QueryLaneTest, WithoutThreadsASubmittedTaskRunsBeforeSubmitReturns) {
  QueryLane lane(LaneOptions(0, 10));
  std::thread::id where;
  const auto ticket = lane.Submit([&] { where = std::this_thread::get_id(); });
  EXPECT_EQ(where, std::this_thread::get_id());
  EXPECT_FALSE(lane.Withdraw(ticket));
  EXPECT_EQ(lane.stats().executed, 1u);
}

// TakeInline: the caller runs its step itself only while the writer is idle and nothing waits;
// otherwise its step goes to the lane threads (below the writer's priority).
TEST(QueryLaneTest, StepsRunInlineOnlyWhileTheWriterIsIdleAndNothingIsQueued) {
  engine::WriterActivity activity;
  QueryLaneOptions options;
  options.threads = 1;
  options.nice_increment = 0;
  options.inline_when_idle = true;
  options.writer_busy = [&activity] { return activity.Busy(); };
  QueryLane lane(options);
  EXPECT_TRUE(lane.TakeInline());
  EXPECT_EQ(lane.stats().inlined, 1u);

  activity.Touch();  // a scan message just arrived
  EXPECT_TRUE(activity.Busy());
  EXPECT_FALSE(lane.TakeInline());

  // An outstanding registration keeps the writer busy however long ago the last message was.
  engine::WriterActivity registering(std::chrono::milliseconds(0));
  registering.Begin();
  options.writer_busy = [&registering] { return registering.Busy(); };
  QueryLane lane2(options);
  EXPECT_FALSE(lane2.TakeInline());
  registering.End();
  EXPECT_FALSE(registering.Busy());
  EXPECT_TRUE(lane2.TakeInline());

  // Idle writer, but a task queued behind a running one: no overtaking.
  Gate gate;
  lane2.Submit([&] { gate.Enter(); });
  ASSERT_TRUE(gate.WaitInside(1));
  lane2.Submit([] {});
  EXPECT_FALSE(lane2.TakeInline());
  gate.Open();
  for (int i = 0; i < 1000 && lane2.stats().executed < 3; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(lane2.stats().executed, 3u);  // 1 inline + 2 on the thread
  EXPECT_EQ(lane2.stats().inlined, 1u);
  EXPECT_TRUE(lane2.TakeInline());

  options.inline_when_idle = false;
  QueryLane never(options);
  EXPECT_FALSE(never.TakeInline());
  QueryLane none(LaneOptions(0, 0));
  EXPECT_TRUE(none.TakeInline());  // no threads: always inline, as before
}

// Burns `ms` of this thread's CPU time.
void BurnCpu(double ms) {
  auto cpu_ms = [] {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
  };
  const double start = cpu_ms();
  while (cpu_ms() - start < ms) {
  }
}

// While the writer is busy the lane threads together use at most share_while_writing of one core:
// 40 ms of tasks at a share of 0.1 take at least ~0.4 s of wall time however fast the machine is
// (a lower bound: a slow machine only makes it longer). With the writer idle there is no budget.
TEST(QueryLaneTest, WhileTheWriterIsBusyTheLaneKeepsToItsShareOfACore) {
  std::atomic<bool> busy{true};
  QueryLaneOptions options;
  options.threads = 2;
  options.nice_increment = 0;
  options.share_while_writing = 0.1;
  options.writer_busy = [&busy] { return busy.load(); };
  constexpr int kTasks = 20;
  constexpr double kTaskMs = 2.0;
  auto run_all = [&](QueryLane& lane) {
    std::atomic<int> done{0};
    const auto start = std::chrono::steady_clock::now();
    for (int i = 0; i < kTasks; ++i) {
      lane.Submit([&] {
        BurnCpu(kTaskMs);
        ++done;
      });
    }
    while (done.load() < kTasks) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
        .count();
  };
  {
    QueryLane lane(options);
    const double wall_ms = run_all(lane);
    // Budget: 0.2 ms to start with, each of the 2 threads may overrun by one task.
    const double allowed_cpu_ms = 0.2 + 2 * kTaskMs;
    EXPECT_GE(wall_ms, (kTasks * kTaskMs - allowed_cpu_ms) / options.share_while_writing);
    EXPECT_GT(lane.stats().budget_waits, 0u);
    EXPECT_EQ(lane.stats().executed, static_cast<uint64_t>(kTasks));
  }
  busy = false;
  {
    QueryLane lane(options);
    run_all(lane);
    EXPECT_EQ(lane.stats().budget_waits, 0u);
    EXPECT_EQ(lane.stats().executed, static_cast<uint64_t>(kTasks));
  }
}

// A step that left a large debt (50 ms of CPU at a share of 0.01: 5 s to repay) does not hold the
// lane once the writer goes idle: the lane checks again at least every 20 ms, so the next queued
// step starts long before the debt would have been repaid.
TEST(QueryLaneTest, AWriterGoneIdleEndsTheBudgetWaitSoon) {
  std::atomic<bool> busy{true};
  QueryLaneOptions options = LaneOptions(1, 0);
  options.share_while_writing = 0.01;
  options.writer_busy = [&busy] { return busy.load(); };
  QueryLane lane(options);
  std::atomic<bool> second{false};
  lane.Submit([] { BurnCpu(50.0); });
  for (int i = 0; i < 1000 && lane.stats().executed < 1; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_EQ(lane.stats().executed, 1u);
  lane.Submit([&] { second = true; });
  for (int i = 0; i < 1000 && lane.stats().budget_waits == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ASSERT_GT(lane.stats().budget_waits, 0u);  // in debt: the second step waits
  EXPECT_FALSE(second.load());
  const auto idle_at = std::chrono::steady_clock::now();
  busy = false;
  while (!second.load() && std::chrono::steady_clock::now() - idle_at < std::chrono::seconds(10)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  EXPECT_TRUE(second.load());
  // Far below the 5 s the debt would take to repay (the lane re-checks every 20 ms at most).
  EXPECT_LT(std::chrono::steady_clock::now() - idle_at, std::chrono::milliseconds(2500));
}

}  // namespace
}  // namespace hybridmap::service
