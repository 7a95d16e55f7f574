#include "server/service/query_lane.h"

#include <spdlog/spdlog.h>
#include <pthread.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>

namespace hybridmap::service {
namespace {

// How often a queued caller checks whether its call was cancelled.
constexpr std::chrono::milliseconds kCancelPollInterval{100};

id_t ThreadId() { return static_cast<id_t>(syscall(SYS_gettid)); }

}  // namespace

struct QueryLane::Job {
  enum class State { kQueued, kRunning, kDone };
  const std::function<grpc::Status()>* body = nullptr;
  State state = State::kQueued;
  grpc::Status status;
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
  job->body = &body;
  std::unique_lock<std::mutex> lock(mu_);
  queue_.push_back(job);
  stats_.queued = static_cast<int>(queue_.size());
  work_.notify_one();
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
  return job->status;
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
    std::shared_ptr<Job> job = queue_.front();
    queue_.pop_front();
    stats_.queued = static_cast<int>(queue_.size());
    job->state = Job::State::kRunning;
    stats_.peak_running = std::max(stats_.peak_running, ++stats_.running);
    lock.unlock();
    grpc::Status status = (*job->body)();
    lock.lock();
    job->status = std::move(status);
    job->state = Job::State::kDone;
    --stats_.running;
    ++stats_.executed;
    job->finished.notify_one();
  }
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
