#include "server/service/query_lane.h"

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace hybridmap::service {
namespace {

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
  QueryLane lane({/*threads=*/2, /*nice_increment=*/0});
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
  QueryLane lane({/*threads=*/1, /*nice_increment=*/0});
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
  QueryLane lane({/*threads=*/1, /*nice_increment=*/0});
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
  QueryLane lane({/*threads=*/2, /*nice_increment=*/5});
  const BodyThread body = RunOnce(lane);
  ASSERT_TRUE(body.status.ok());
  EXPECT_NE(body.thread, std::this_thread::get_id());
  EXPECT_EQ(body.nice, caller_nice + 5);
  EXPECT_EQ(lane.thread_nice(), caller_nice + 5);
  EXPECT_EQ(ThreadNice(), caller_nice);  // the caller's own priority is untouched
}

TEST(QueryLaneTest, WithoutThreadsBodiesRunInlineAllAtOnce) {
  QueryLane lane({/*threads=*/0, /*nice_increment=*/10});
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
  QueryLane lane({/*threads=*/2, /*nice_increment=*/3});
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
  QueryLane lane({/*threads=*/1, /*nice_increment=*/0});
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
  QueryLane lane({/*threads=*/0, /*nice_increment=*/10});
  std::thread::id where;
  const auto ticket = lane.Submit([&] { where = std::this_thread::get_id(); });
  EXPECT_EQ(where, std::this_thread::get_id());
  EXPECT_FALSE(lane.Withdraw(ticket));
  EXPECT_EQ(lane.stats().executed, 1u);
}

}  // namespace
}  // namespace hybridmap::service
