#include "service/query_lane.h"

#include <pthread.h>
#include <spdlog/spdlog.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <ctime>

namespace hybridmap::service {
namespace {

// How often a queued caller checks whether its call was cancelled.
constexpr std::chrono::milliseconds kCancelPollInterval{100};

id_t ThreadId() { return static_cast<id_t>(syscall(SYS_gettid)); }

// The budget's bucket holds at most this much CPU time: a lane thread that waited for the budget
// may then run about one 77 KB tile's step (50-70 µs) or a few of them, not a long burst.
constexpr int64_t kBudgetBurstNs = 200'000;

int64_t ThreadCpuNs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

}  // namespace

class QueryLane::Ticket {
 public:
  enum class State { kQueued, kRunning, kDone };
  std::function<void()> task;
  State state = State::kQueued;
  std::condition_variable finished;  // under mu_
};

QueryLane::QueryLane(const QueryLaneOptions& options) : options_(options) {
  errno = 0;
  thread_nice_ = getpriority(PRIO_PROCESS, ThreadId());
  if (errno != 0) thread_nice_ = 0;
  threads_.reserve(static_cast<size_t>(std::max(0, options_.threads)));
  for (int i = 0; i < options_.threads; ++i) threads_.emplace_back([this] { Loop(); });
}

QueryLane::~QueryLane() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  work_.notify_all();
  for (std::thread& t : threads_) t.join();
}

grpc::Status QueryLane::Run(const std::function<bool()>& cancelled,
                            const std::function<grpc::Status()>& body) {
  if (threads_.empty()) {
    grpc::Status status = body();
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.executed;
    return status;
  }
  auto job = std::make_shared<Job>();
  grpc::Status status;
  job->task = [&status, &body] { status = body(); };
  std::unique_lock<std::mutex> lock(mu_);
  EnqueueLocked(job);
  while (job->state != Job::State::kDone) {
    job->finished.wait_for(lock, kCancelPollInterval);
    if (job->state == Job::State::kQueued && cancelled && cancelled()) {
      queue_.erase(std::find(queue_.begin(), queue_.end(), job));
      stats_.queued = static_cast<int>(queue_.size());
      ++stats_.withdrawn;
      return grpc::Status(grpc::StatusCode::CANCELLED,
                          "cancelled while waiting for a query thread");
    }
  }
  return status;
}

std::shared_ptr<QueryLane::Ticket> QueryLane::Submit(std::function<void()> task) {
  auto job = std::make_shared<Job>();
  if (threads_.empty()) {
    job->state = Job::State::kDone;
    task();
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.executed;
    return job;
  }
  job->task = std::move(task);
  std::lock_guard<std::mutex> lock(mu_);
  EnqueueLocked(job);
  return job;
}

bool QueryLane::TakeInline() {
  if (threads_.empty()) return true;
  if (!options_.inline_when_idle) return false;
  std::lock_guard<std::mutex> lock(mu_);
  // Nothing waits and nobody writes: no reason to pay for the hand-off.
  if (!queue_.empty() || (options_.writer_busy && options_.writer_busy())) return false;
  ++stats_.executed;
  ++stats_.inlined;
  return true;
}

bool QueryLane::Withdraw(const std::shared_ptr<Ticket>& ticket) {
  if (!ticket) return false;
  std::lock_guard<std::mutex> lock(mu_);
  if (ticket->state != Job::State::kQueued) return false;
  const auto it = std::find(queue_.begin(), queue_.end(), ticket);
  if (it == queue_.end()) return false;
  queue_.erase(it);
  ticket->state = Job::State::kDone;
  stats_.queued = static_cast<int>(queue_.size());
  ++stats_.withdrawn;
  return true;
}

void QueryLane::EnqueueLocked(const std::shared_ptr<Job>& job) {
  queue_.push_back(job);
  stats_.queued = static_cast<int>(queue_.size());
  work_.notify_one();
}

void QueryLane::Loop() {
  pthread_setname_np(pthread_self(), kQueryLaneThreadName);  // for top -H and query_bench
  // Below the map writer: lowering needs no privilege, and the thread never raises it again.
  const id_t tid = ThreadId();
  errno = 0;
  const int nice_now = getpriority(PRIO_PROCESS, tid);
  if (errno == 0 && options_.nice_increment > 0) {
    if (setpriority(PRIO_PROCESS, tid, nice_now + options_.nice_increment) != 0) {
      spdlog::warn("query lane: cannot lower the thread's priority");
    } else {
      std::lock_guard<std::mutex> lock(mu_);
      thread_nice_ = getpriority(PRIO_PROCESS, tid);
    }
  }
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    work_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stopping, and every queued call has run
    if (!stopping_ && Budgeted()) {
      const std::chrono::nanoseconds wait = BudgetWaitLocked();
      if (wait.count() > 0) {
        ++stats_.budget_waits;
        // Woken early by stopping_ or new work; either way the budget is checked again.
        work_.wait_for(lock, wait);
        continue;
      }
    }
    std::shared_ptr<Job> job = queue_.front();
    queue_.pop_front();
    stats_.queued = static_cast<int>(queue_.size());
    job->state = Job::State::kRunning;
    stats_.peak_running = std::max(stats_.peak_running, ++stats_.running);
    lock.unlock();
    const int64_t cpu_before = Budgeted() ? ThreadCpuNs() : 0;
    job->task();
    job->task = nullptr;  // what it captured goes now, not when the last ticket holder lets go
    const int64_t cpu_used = Budgeted() ? ThreadCpuNs() - cpu_before : 0;
    lock.lock();
    budget_ns_ -= cpu_used;
    job->state = Job::State::kDone;
    --stats_.running;
    ++stats_.executed;
    job->finished.notify_one();
  }
}

std::chrono::nanoseconds QueryLane::BudgetWaitLocked() {
  const auto now = std::chrono::steady_clock::now();
  if (!options_.writer_busy()) {
    budget_full_ = true;  // idle: no limit, and a full bucket when the writer starts
    return std::chrono::nanoseconds(0);
  }
  if (budget_full_) {
    budget_full_ = false;
    budget_ns_ = kBudgetBurstNs;
    budget_refilled_ = now;
  }
  const double elapsed = static_cast<double>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(now - budget_refilled_).count());
  budget_refilled_ = now;
  budget_ns_ = std::min<int64_t>(
      kBudgetBurstNs, budget_ns_ + static_cast<int64_t>(elapsed * options_.share_while_writing));
  if (budget_ns_ > 0) return std::chrono::nanoseconds(0);
  // Until the debt is repaid (at least a millisecond: no busy polling; at most 20 ms, so that a
  // writer gone idle meanwhile is noticed soon even after a long step left a large debt).
  const double share = std::max(options_.share_while_writing, 1e-3);
  const int64_t repaid_ns = static_cast<int64_t>(static_cast<double>(1 - budget_ns_) / share);
  return std::chrono::nanoseconds(std::clamp<int64_t>(repaid_ns, 1'000'000, 20'000'000));
}

QueryLaneStats QueryLane::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stats_;
}

int QueryLane::thread_nice() const {
  std::lock_guard<std::mutex> lock(mu_);
  return thread_nice_;
}

}  // namespace hybridmap::service
