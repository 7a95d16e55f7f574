#include "service/ack_stream.h"

#include <chrono>
#include <utility>

namespace hybridmap::service {

AckStream::AckStream(Stream* stream, const std::atomic<bool>* draining)
    : stream_(stream), draining_(draining), writer_([this] { Run(); }) {}

AckStream::~AckStream() { Close(); }

void AckStream::Push(v1::ScanAck ack) {
  std::lock_guard<std::mutex> lock(mu_);
  if (closed_) return;
  queue_.push_back(std::move(ack));
  changed_.notify_all();
}

void AckStream::ExpectRegistration() {
  std::lock_guard<std::mutex> lock(mu_);
  ++owed_;
}

void AckStream::RegistrationDone() {
  std::lock_guard<std::mutex> lock(mu_);
  if (owed_ > 0) --owed_;
  changed_.notify_all();
}

void AckStream::WaitForRegistrations(grpc::ServerContext* context) {
  std::unique_lock<std::mutex> lock(mu_);
  while (owed_ > 0 && !draining_->load() && !context->IsCancelled() && !broken_.load()) {
    changed_.wait_for(lock, std::chrono::milliseconds(100));
  }
  // Let the writer drain what was pushed before returning.
  while (!queue_.empty() && !draining_->load() && !context->IsCancelled() && !broken_.load()) {
    changed_.wait_for(lock, std::chrono::milliseconds(20));
  }
}

void AckStream::Close() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
    changed_.notify_all();
  }
  if (writer_.joinable()) writer_.join();
}

void AckStream::Run() {
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    changed_.wait(lock, [&] { return closed_ || !queue_.empty(); });
    if (queue_.empty()) return;  // closed and flushed
    v1::ScanAck ack = std::move(queue_.front());
    queue_.pop_front();
    if (draining_->load() || broken_.load()) {
      queue_.clear();
      changed_.notify_all();
      if (closed_) return;
      continue;
    }
    lock.unlock();
    const bool ok = stream_->Write(ack);
    lock.lock();
    if (!ok) broken_.store(true);
    changed_.notify_all();
  }
}

}  // namespace hybridmap::service
