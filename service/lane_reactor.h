// The query service's streamed answers on gRPC's callback API, each step on the query lane:
// MessageSource (one answer, one message per step), LaneWriteReactor (the call), PagedSource (a
// unary answer computed whole, then sent in pages: answer_pages.h). Internal to service/.
#ifndef HYBRIDMAP_SERVICE_LANE_REACTOR_H_
#define HYBRIDMAP_SERVICE_LANE_REACTOR_H_

#include <grpcpp/grpcpp.h>

#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "service/answer_pages.h"
#include "service/query_lane.h"
#include "service/status.h"

namespace hybridmap::service {

// One streamed answer, produced one message at a time: a callback handler runs each step on the
// query lane (LaneWriteReactor).
template <typename Message>
class MessageSource {
 public:
  virtual ~MessageSource() = default;
  // Fills *out with the next message and returns true (*last: it is the final one), or returns
  // false when the answer is complete. The first call also checks the request and resolves the
  // version; an error ends the call with that status (before any message: nothing is sent).
  virtual absl::StatusOr<bool> Next(Message* out, bool* last) = 0;
};

// A server-streaming call on gRPC's callback API whose steps run on the query lane: each step
// produces one message of `source` and starts its write (the final one together with the status,
// StartWriteAndFinish), then returns; the write's completion queues the next step. No gRPC thread
// waits for the lane, and a lane thread is not held while the client reads (between two steps the
// call is queued behind the others). A call cancelled while a step is queued is withdrawn at once.
// Without lane threads, and with inline_when_idle while the writer is idle and nothing is queued
// (QueryLane::TakeInline), a step runs right on gRPC's callback thread. Deletes itself when done.
template <typename Message>
class LaneWriteReactor final : public grpc::ServerWriteReactor<Message> {
 public:
  LaneWriteReactor(QueryLane* lane, std::unique_ptr<MessageSource<Message>> source)
      : lane_(*lane), source_(std::move(source)) {
    Schedule();
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      this->Finish(grpc::Status(grpc::StatusCode::CANCELLED, "client went away"));
      return;
    }
    Schedule();
  }
  void OnCancel() override {
    bool withdrawn = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      withdrawn = lane_.Withdraw(ticket_);
      if (withdrawn) ticket_.reset();
    }
    if (withdrawn) {
      this->Finish(
          grpc::Status(grpc::StatusCode::CANCELLED, "cancelled while waiting for a query thread"));
    }
  }
  void OnDone() override { delete this; }

 private:
  void Schedule() {
    if (lane_.TakeInline()) {  // no lane threads, or the writer idle and nothing queued
      Step();
      return;
    }
    // Under mu_: the step (already running on a lane thread, maybe) waits until ticket_ is set.
    std::lock_guard<std::mutex> lock(mu_);
    ticket_ = lane_.Submit([this] { Step(); });
  }
  // Nothing of `this` is touched after the write or Finish is started: OnDone may delete it.
  void Step() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      ticket_.reset();
    }
    bool last = false;
    absl::StatusOr<bool> produced = source_->Next(&message_, &last);
    if (!produced.ok()) {
      this->Finish(ToGrpcStatus(produced.status()));
    } else if (!*produced) {
      this->Finish(grpc::Status::OK);
    } else if (last) {
      this->StartWriteAndFinish(&message_, grpc::WriteOptions(), grpc::Status::OK);
    } else {
      this->StartWrite(&message_);
    }
  }

  QueryLane& lane_;
  const std::unique_ptr<MessageSource<Message>> source_;
  Message message_;  // being written; reused by the next step
  std::mutex mu_;
  std::shared_ptr<QueryLane::Ticket> ticket_;  // the queued step, if any (under mu_)
};

// A streamed form of a unary answer: `compute` builds the whole answer on the first step (every
// check, every error before the first message), then it goes out in pages (AnswerPager over the
// repeated message fields `fields`).
template <typename Message>
class PagedSource final : public MessageSource<Message> {
 public:
  PagedSource(std::function<grpc::Status(Message*)> compute, std::vector<int> fields)
      : compute_(std::move(compute)), fields_(std::move(fields)) {}

  absl::StatusOr<bool> Next(Message* out, bool* last) override {
    if (compute_) {
      auto whole = std::make_unique<Message>();
      const grpc::Status computed = compute_(whole.get());
      compute_ = nullptr;
      if (!computed.ok()) return FromGrpcStatus(computed);
      pager_.emplace(std::move(whole), fields_);
    }
    if (pager_->done()) return false;
    pager_->Next(out);
    *last = pager_->done();
    return true;
  }

 private:
  std::function<grpc::Status(Message*)> compute_;  // null once run
  const std::vector<int> fields_;
  std::optional<AnswerPager> pager_;
};

// The call of a streamed form: `body` (a handler body of `service` filling the whole answer)
// run on `request` by the first step, then the answer in pages over `fields`.
template <typename Service, typename Request, typename Message>
grpc::ServerWriteReactor<Message>* PagedAnswer(
    QueryLane* lane, Service* service,
    grpc::Status (Service::*body)(grpc::ServerContextBase*, const Request*, Message*),
    grpc::CallbackServerContext* context, const Request& request, std::vector<int> fields) {
  auto compute = [service, body, context, request](Message* out) {
    return (service->*body)(context, &request, out);
  };
  return new LaneWriteReactor<Message>(
      lane, std::make_unique<PagedSource<Message>>(std::move(compute), std::move(fields)));
}

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_LANE_REACTOR_H_
