// The writing side of one StreamScans call: a thread that sends acknowledgements while the
// handler thread keeps reading (gRPC allows one reader and one writer at a time on a stream).
//
// RECEIVED acks are pushed by the handler thread after the commit; REGISTERED/UNREGISTERED acks
// by the map's worker thread when it has processed a scan. Push is thread-safe. After Close()
// nothing more is written (pushes are dropped), and once `draining` is set no ack is written at
// all: after shutdown begins the server acknowledges nothing.
#ifndef HYBRIDMAP_SERVICE_ACK_STREAM_H_
#define HYBRIDMAP_SERVICE_ACK_STREAM_H_

#include <grpcpp/grpcpp.h>

#include <atomic>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "hybridmap/v1/ingest.grpc.pb.h"

namespace hybridmap::service {

class AckStream {
 public:
  using Stream = grpc::ServerReaderWriter<v1::ScanAck, v1::ScanUpload>;
  AckStream(Stream* stream, const std::atomic<bool>* draining);
  ~AckStream();  // Close()s
  AckStream(const AckStream&) = delete;
  AckStream& operator=(const AckStream&) = delete;

  void Push(v1::ScanAck ack);
  // One more registration ack is owed on this stream / it has been pushed (or will never be).
  void ExpectRegistration();
  void RegistrationDone();
  // Blocks until no registration ack is owed, the call is cancelled or shutdown begins.
  void WaitForRegistrations(grpc::ServerContext* context);
  // Writes what is queued (unless draining), then stops the writer thread.
  void Close();
  // A write failed: the client is gone.
  bool broken() const { return broken_.load(); }

 private:
  void Run();

  Stream* const stream_;
  const std::atomic<bool>* const draining_;
  std::mutex mu_;
  std::condition_variable changed_;
  std::deque<v1::ScanAck> queue_ ABSL_GUARDED_BY(mu_);
  size_t owed_ ABSL_GUARDED_BY(mu_) = 0;
  bool closed_ ABSL_GUARDED_BY(mu_) = false;
  std::atomic<bool> broken_{false};
  std::thread writer_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ACK_STREAM_H_
