// End to end: what clients that stall may pin in hybridmapd. The real server process on
// 127.0.0.1 with a temporary SQLite file, raw Ingest streams and the real uploader, real Draco
// payloads. What must hold (docs/reliability.md "Ingest"): the bytes of partly received scans
// over all streams stay within max_partial_scan_bytes; a scan with no room is refused at its
// first chunk with RESOURCE_EXHAUSTED, the retry hint the uploader follows, and a message naming
// the scan; the room comes back when a stalled stream ends.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "client/client.h"
#include "client/scan_message.h"
#include "client/scan_uploader.h"
#include "core/draco_codec.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "proto/wire.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using grpc::StatusCode;
using testing::ServerProcess;
using testing::TempDir;

constexpr char kMap[] = "lab";
constexpr char kRobot[] = "r1";
constexpr int kChunks = 4;

// 20 000 points scattered over a 12 × 12 × 3 m box (tens of KB once encoded).
core::PointCloud RandomCloud(int seed) {
  std::mt19937 rng(static_cast<uint32_t>(seed));
  std::uniform_real_distribution<float> xy(-6.0f, 6.0f), z(0.0f, 3.0f);
  core::PointCloud cloud;
  cloud.points.resize(20000);
  for (auto& p : cloud.points) p = {xy(rng), xy(rng), z(rng)};
  return cloud;
}

// The messages of one scan (seq `seq` of `session`) in kChunks chunks.
std::vector<v1::ScanUpload> ScanMessages(const core::EncodedCloud& encoded,
                                         const std::string& session, uint64_t seq) {
  client::ScanHeaderFields fields{
      kMap, kRobot, session, seq, int64_t(seq) * 1'000'000, {}, {}, v1::SENSOR_KIND_TOF_CAMERA};
  auto uploads = client::BuildScanUploads(fields, encoded, encoded.bytes.size() / kChunks + 1);
  EXPECT_TRUE(uploads.ok()) << uploads.status();
  return uploads.value_or(std::vector<v1::ScanUpload>{});
}

// A stream that sent the first chunk of a scan and then stalls (never half-closes).
struct StalledStream {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>> stream;
};

std::unique_ptr<StalledStream> StallAfterFirstChunk(v1::Ingest::Stub* ingest,
                                                    const core::EncodedCloud& encoded,
                                                    const std::string& session) {
  auto open = std::make_unique<StalledStream>();
  open->stream = ingest->StreamScans(&open->context);
  EXPECT_TRUE(open->stream->Write(ScanMessages(encoded, session, 1).front()));
  return open;
}

// One whole scan on a stream of its own, half-closed: the stream's status and trailers.
struct Sent {
  grpc::Status status;
  std::string retry_after_ms;  // the hint, when the server gave one
};

Sent SendWholeScan(v1::Ingest::Stub* ingest, const core::EncodedCloud& encoded,
                   const std::string& session, uint64_t seq) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stream = ingest->StreamScans(&context);
  for (const v1::ScanUpload& m : ScanMessages(encoded, session, seq)) {
    if (!stream->Write(m)) break;
  }
  stream->WritesDone();
  v1::ScanAck ack;
  while (stream->Read(&ack)) {
  }
  Sent sent;
  sent.status = stream->Finish();
  const auto& trailers = context.GetServerTrailingMetadata();
  if (auto it = trailers.find(wire::kRetryAfterMsKey); it != trailers.end()) {
    sent.retry_after_ms.assign(it->second.data(), it->second.size());
  }
  return sent;
}

class OneScan final : public client::ScanSource {
 public:
  size_t size() const override { return 1; }
  absl::StatusOr<client::Scan> Get(size_t) override {
    client::Scan scan;
    scan.stamp_ns = 1'000'000;
    scan.cloud = RandomCloud(3);
    return scan;
  }
};

// hybridmapd with room for two partly received scans of `encoded_`, not three, and map kMap.
class LimitsE2ETest : public ::testing::Test {
 protected:
  void StartServer(const std::string& more_config) {
    absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(RandomCloud(1), {});
    ASSERT_TRUE(encoded.ok()) << encoded.status();
    encoded_ = *std::move(encoded);
    scan_bytes_ = encoded_.bytes.size();
    budget_ = scan_bytes_ * 5 / 2;
    std::ofstream(dir_.File("hybridmapd.yaml"))
        << "max_scan_bytes: " << scan_bytes_ * 2 << "\nmax_partial_scan_bytes: " << budget_ << "\n"
        << more_config;
    server_ =
        std::make_unique<ServerProcess>(HYBRIDMAPD_PATH, dir_.File("map.sqlite"), dir_.path());
    ASSERT_TRUE(server_->Start(
        0, {"--hybrid-pass", "off", "--models", "none", "--config", dir_.File("hybridmapd.yaml")}));
    ASSERT_TRUE(client::Client(client::CreateChannel(server_->address())).CreateMap(kMap, "").ok());
    ingest_ = v1::Ingest::NewStub(
        grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  }

  TempDir dir_;
  core::EncodedCloud encoded_;
  size_t scan_bytes_ = 0;
  size_t budget_ = 0;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<v1::Ingest::Stub> ingest_;
};

TEST_F(LimitsE2ETest, PartlyReceivedScansOfAllStreamsStayWithinTheirBudget) {
  ASSERT_NO_FATAL_FAILURE(StartServer(""));
  const core::EncodedCloud* encoded = &encoded_;
  v1::Ingest::Stub* ingest = ingest_.get();
  ServerProcess& server = *server_;
  const size_t budget = budget_;
  const size_t scan_bytes = scan_bytes_;

  std::vector<std::unique_ptr<StalledStream>> stalled;
  stalled.push_back(StallAfterFirstChunk(ingest, *encoded, "r1.a"));
  stalled.push_back(StallAfterFirstChunk(ingest, *encoded, "r1.b"));
  // A third scan is refused as soon as the server has taken both first chunks (until then it
  // fits and is stored: the next seq is tried).
  Sent third;
  uint64_t seq = 0;
  while (++seq <= 100) {
    third = SendWholeScan(ingest, *encoded, "r1.c", seq);
    if (!third.status.ok()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_EQ(third.status.error_code(), StatusCode::RESOURCE_EXHAUSTED)
      << third.status.error_message();
  EXPECT_EQ(third.status.error_message(),
            "scan seq " + std::to_string(seq) +
                " of session \"r1.c\": the scans partly received on all streams fill the "
                "server's " +
                std::to_string(budget) +
                " bytes for them (max_partial_scan_bytes): no room for this scan's " +
                std::to_string(scan_bytes) + " bytes now; retry in 1000 ms");
  EXPECT_EQ(third.retry_after_ms, "1000");

  // The uploader, refused while both streams stall, gets through once one of them ends.
  client::Client uploader_client(client::CreateChannel(server.address()));
  client::UploadResult upload;
  std::thread uploader([&] {
    OneScan source;
    upload = client::ScanUploader(uploader_client, {kMap, kRobot, "r1.d"}, {}).Run(source);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  stalled.front()->context.TryCancel();
  uploader.join();
  EXPECT_TRUE(upload.status.ok()) << upload.status;
  EXPECT_EQ(upload.summary.acked, 1u);
  stalled.back()->context.TryCancel();
  for (auto& s : stalled) s->stream->Finish();
  EXPECT_EQ(server.Terminate(), 0);
}

// A stream's status once the server ends it (the client waits up to kClientWaitS for that).
constexpr int kClientWaitS = 20;

grpc::Status FinishWhenServerEnds(StalledStream* s) {
  v1::ScanAck ack;
  while (s->stream->Read(&ack)) {
  }
  return s->stream->Finish();
}

TEST_F(LimitsE2ETest, IdleUploadStreamsAndHalfSentScansAreEnded) {
  ASSERT_NO_FATAL_FAILURE(StartServer("upload_idle_ms: 3000\npartial_scan_idle_ms: 500\n"));
  const core::EncodedCloud* encoded = &encoded_;
  v1::Ingest::Stub* ingest = ingest_.get();
  ServerProcess& server = *server_;

  // A stream that stored a scan and then sends nothing, and two that stall in mid-scan, each
  // holding its scan's bytes.
  auto quiet = std::make_unique<StalledStream>();
  quiet->context.set_deadline(std::chrono::system_clock::now() +
                              std::chrono::seconds(kClientWaitS));
  quiet->stream = ingest->StreamScans(&quiet->context);
  for (const v1::ScanUpload& m : ScanMessages(*encoded, "r1.quiet", 1)) quiet->stream->Write(m);
  v1::ScanAck ack;
  ASSERT_TRUE(quiet->stream->Read(&ack));
  EXPECT_EQ(ack.state(), v1::SCAN_STATE_RECEIVED);
  std::vector<std::unique_ptr<StalledStream>> stalled;
  for (const char* session : {"r1.a", "r1.b"}) {
    stalled.push_back(std::make_unique<StalledStream>());
    StalledStream& s = *stalled.back();
    s.context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(kClientWaitS));
    s.stream = ingest->StreamScans(&s.context);
    ASSERT_TRUE(s.stream->Write(ScanMessages(*encoded, session, 1).front()));
  }
  // The server ends them (before: they stayed until the client's deadline, DEADLINE_EXCEEDED).
  for (auto& s : stalled) {
    const grpc::Status status = FinishWhenServerEnds(s.get());
    EXPECT_EQ(status.error_code(), StatusCode::CANCELLED) << status.error_message();
  }
  // Their bytes are free again once their handlers have returned (the client may see CANCELLED
  // a moment before): a whole scan fits, which it would not beside two held ones.
  Sent after;
  for (int attempt = 0; attempt < 100; ++attempt) {
    after = SendWholeScan(ingest, *encoded, "r1.c", 1);
    if (after.status.error_code() != StatusCode::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_TRUE(after.status.ok()) << after.status.error_message();
  const grpc::Status quiet_status = FinishWhenServerEnds(quiet.get());
  EXPECT_EQ(quiet_status.error_code(), StatusCode::CANCELLED) << quiet_status.error_message();
  // What the quiet stream stored stays.
  client::Client reader(client::CreateChannel(server.address()));
  absl::StatusOr<client::SessionState> state = reader.GetSessionState(kMap, "r1.quiet");
  ASSERT_TRUE(state.ok()) << state.status();
  EXPECT_EQ(state->last_seq, 1u);
  EXPECT_EQ(server.Terminate(), 0);
}

// Scans of RandomCloud, the source taking `pause` before scan `slow` (0-based): a robot that
// stands still for a while between two scans.
class SlowSource : public client::ScanSource {
 public:
  SlowSource(size_t n, size_t slow, std::chrono::milliseconds pause)
      : n_(n), slow_(slow), pause_(pause) {}
  size_t size() const override { return n_; }
  absl::StatusOr<client::Scan> Get(size_t i) override {
    if (i == slow_ && !paused_) {
      paused_ = true;
      std::this_thread::sleep_for(pause_);
    }
    client::Scan scan;
    scan.stamp_ns = static_cast<int64_t>(i + 1) * 100'000'000;
    scan.cloud = RandomCloud(static_cast<int>(i) + 2);
    return scan;
  }

 private:
  size_t n_;
  size_t slow_;
  std::chrono::milliseconds pause_;
  bool paused_ = false;
};

// The server ends an upload stream idle for upload_idle_ms (CANCELLED); the uploader, whose source
// took longer than that for its next scan, opens another and goes on where the session stands:
// every scan stored once. Its wait for the source is not counted as the server's lack of
// progress (the pause is longer than give_up_without_progress). Before, the upload stopped with
// CANCELLED.
TEST_F(LimitsE2ETest, AnUploadWhoseStreamTheServerEndedWhileIdleGoesOnOnANewStream) {
  ASSERT_NO_FATAL_FAILURE(StartServer("upload_idle_ms: 500\n"));
  client::Client robot(client::CreateChannel(server_->address()));
  client::UploadOptions options;
  options.wait_for_registration = false;
  options.give_up_without_progress = std::chrono::milliseconds(1500);
  options.max_unacked_scans = 1;  // the pause comes after the last ack (as a live robot's)
  SlowSource source(5, 2, std::chrono::milliseconds(2500));
  const client::UploadResult result =
      client::ScanUploader(robot, {kMap, kRobot, "r1.slow"}, options).Run(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_GE(result.summary.retries, 1u) << "the server did not end the idle stream";
  EXPECT_EQ(result.summary.acked + result.summary.skipped_by_resume, 5u);
  absl::StatusOr<client::SessionState> state = robot.GetSessionState(kMap, "r1.slow");
  ASSERT_TRUE(state.ok()) << state.status();
  EXPECT_EQ(state->last_seq, 5u);
  EXPECT_EQ(state->scan_count, 5u);
  EXPECT_EQ(server_->Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
