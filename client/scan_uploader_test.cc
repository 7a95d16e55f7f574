// ScanUploader against a fake Ingest service on 127.0.0.1:0: chunk reassembly and CRC, resume
// after a dropped stream, idempotent re-runs, non-retryable errors, quota refusals and their
// hints, giving up; registration acks (interleaved, after the half-close, delayed beyond the ack
// timeout, withheld).
#include "client/scan_uploader.h"

#include <grpcpp/grpcpp.h>

#include <map>
#include <mutex>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "client/scan_message.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "proto/wire.h"

namespace hybridmap::client {
namespace {

using ::testing::HasSubstr;

class FakeIngest final : public v1::Ingest::Service {
 public:
  struct Session {
    std::string robot_id;
    std::set<uint64_t> seqs;
  };

  grpc::Status StreamScans(grpc::ServerContext* context,
                           grpc::ServerReaderWriter<v1::ScanAck, v1::ScanUpload>* stream) override {
    v1::ScanUpload message;
    v1::ScanHeader header;
    std::string payload;
    int stored_on_stream = 0;
    std::vector<v1::ScanAck> registrations;  // of scans newly stored on this stream, not yet sent
    while (stream->Read(&message)) {
      if (message.ByteSizeLong() > kMaxMessageBytes) {
        return {grpc::StatusCode::RESOURCE_EXHAUSTED, "message over 4 MiB"};
      }
      if (message.chunk_index() == 0) {
        if (!message.has_header()) return {grpc::StatusCode::INVALID_ARGUMENT, "no header"};
        header = message.header();
        payload.clear();
      } else if (message.has_header()) {
        return {grpc::StatusCode::INVALID_ARGUMENT, "header on a later chunk"};
      }
      payload += message.data();
      if (message.chunk_index() + 1 < message.chunk_count()) continue;
      std::lock_guard<std::mutex> lock(mu_);
      if (message.chunk_count() > 1) ++chunked_scans_;
      if (payload.size() != header.payload_bytes() ||
          wire::PayloadCrc32(payload) != header.payload_crc32()) {
        return {grpc::StatusCode::INVALID_ARGUMENT, "payload_crc32 mismatch"};
      }
      if (header.seq() == quota_seq_ && quota_refusals_ > 0) {  // nothing of it stored
        --quota_refusals_;
        context->AddTrailingMetadata(wire::kRetryAfterMsKey, std::to_string(quota_retry_after_ms_));
        return {grpc::StatusCode::RESOURCE_EXHAUSTED, "token t is over its rate"};
      }
      if (header.seq() == reject_seq_) {
        return {grpc::StatusCode::INVALID_ARGUMENT, "header.odom_pose: quaternion not unit"};
      }
      auto decoded = core::DecodeDraco(payload, core::DracoDecodeLimits{});
      if (!decoded.ok() || decoded->size() != header.encoding().point_count()) {
        return {grpc::StatusCode::INVALID_ARGUMENT, "payload does not decode"};
      }
      Session& session = sessions_[header.session_id()];
      session.robot_id = header.robot_id();
      const bool duplicate = !session.seqs.insert(header.seq()).second;
      if (!duplicate) ++stored_;
      sensor_kinds_[header.seq()] = header.sensor_kind();
      quantization_bits_[header.seq()] = header.encoding().quantization_bits();
      ++stored_on_stream;
      if (drop_after_storing_ > 0 && --drop_after_storing_ == 0) {
        return {grpc::StatusCode::UNAVAILABLE, "server shutting down"};
      }
      v1::ScanAck ack;
      ack.set_session_id(header.session_id());
      ack.set_seq(header.seq());
      ack.set_state(v1::SCAN_STATE_RECEIVED);
      ack.set_duplicate(duplicate);
      stream->Write(ack);
      if (!duplicate) registrations.push_back(RegistrationAck(header));
      // Interleaved: the result of the scan before arrives before the next RECEIVED ack.
      if (interleave_ && registrations.size() > 1) {
        stream->Write(registrations.front());
        registrations.erase(registrations.begin());
      }
    }
    // Half-closed by the client: the outstanding registration acks, then the end of the call.
    if (withhold_registrations_ && !registrations.empty()) {
      while (!context->IsCancelled()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
      return {grpc::StatusCode::CANCELLED, "cancelled"};
    }
    std::this_thread::sleep_for(registration_delay_);
    for (const v1::ScanAck& ack : registrations) stream->Write(ack);
    return grpc::Status::OK;
  }

  v1::ScanAck RegistrationAck(const v1::ScanHeader& header) const {
    v1::ScanAck ack;
    ack.set_session_id(header.session_id());
    ack.set_seq(header.seq());
    const bool ok = header.seq() != unregistered_seq_;
    ack.set_state(ok ? v1::SCAN_STATE_REGISTERED : v1::SCAN_STATE_UNREGISTERED);
    ack.mutable_corrected_pose()->mutable_translation()->set_x(
        header.odom_pose().translation().x() + (ok ? 0.01 : 0.0));
    ack.mutable_corrected_pose()->mutable_rotation()->set_w(1.0);
    ack.mutable_quality()->set_fitness_rmse_m(0.004);
    ack.mutable_quality()->set_converged(ok);
    ack.set_version(static_cast<int64_t>(header.seq()));
    if (!ok) ack.set_reason("poor fitness");
    return ack;
  }

  grpc::Status GetSessionState(grpc::ServerContext* /*context*/,
                               const v1::GetSessionStateRequest* request,
                               v1::SessionState* response) override {
    std::lock_guard<std::mutex> lock(mu_);
    ++state_calls_;
    auto it = sessions_.find(request->session_id());
    if (it == sessions_.end() || forget_state_) return grpc::Status::OK;
    response->set_exists(true);
    response->set_robot_id(it->second.robot_id);
    response->set_last_seq(*it->second.seqs.rbegin());
    response->set_scan_count(it->second.seqs.size());
    return grpc::Status::OK;
  }

  std::mutex mu_;
  std::map<std::string, Session> sessions_;
  int stored_ = 0;
  int chunked_scans_ = 0;
  std::map<uint64_t, v1::SensorKind> sensor_kinds_;  // by seq, as last received
  std::map<uint64_t, uint32_t> quantization_bits_;   // by seq, as last received
  int state_calls_ = 0;
  int drop_after_storing_ = 0;  // > 0: end the stream UNAVAILABLE right after storing that scan
  uint64_t reject_seq_ = 0;
  // A quota refuses scan quota_seq_ this many times, with this retry hint.
  uint64_t quota_seq_ = 0;
  int quota_refusals_ = 0;
  int64_t quota_retry_after_ms_ = 0;
  bool forget_state_ = false;  // GetSessionState pretends nothing is stored
  // Registration acks: one per newly stored scan, after the half-close unless interleaved.
  bool interleave_ = false;
  bool withhold_registrations_ = false;  // never send them; hold the call until cancelled
  std::chrono::milliseconds registration_delay_{0};  // before sending them after the half-close
  uint64_t unregistered_seq_ = 0;                    // this seq is acked UNREGISTERED
};

class TestSource : public ScanSource {
 public:
  TestSource(size_t count, size_t points_per_scan) : count_(count), points_(points_per_scan) {}
  size_t size() const override { return count_; }
  absl::StatusOr<Scan> Get(size_t index) override {
    ++gets_;
    if (index == fail_index_) return absl::DataLossError("cannot read scan file");
    std::mt19937 rng(static_cast<uint32_t>(index));
    std::uniform_real_distribution<float> u(-4.0f, 4.0f);
    Scan scan;
    scan.stamp_ns = static_cast<int64_t>(index) * 100'000'000;
    scan.odom_pose.translation = Eigen::Vector3d(0.1 * index, 0, 0);
    scan.name = "scan" + std::to_string(index) + ".pcd";
    if (odd_planar_laser_ && index % 2 == 1) scan.sensor_kind = SensorKind::kLidar2dPlanar;
    for (size_t i = 0; i < points_; ++i) scan.cloud.points.emplace_back(u(rng), u(rng), u(rng));
    return scan;
  }
  size_t gets_ = 0;
  size_t fail_index_ = static_cast<size_t>(-1);
  bool odd_planar_laser_ = false;  // odd indices name their own kind: kLidar2dPlanar

 private:
  size_t count_;
  size_t points_;
};

class ScanUploaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(&service_);
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    client_ = std::make_unique<Client>(CreateChannel("127.0.0.1:" + std::to_string(port)));
    options_.backoff.initial_backoff = std::chrono::milliseconds(5);
    options_.backoff.max_backoff = std::chrono::milliseconds(20);
    options_.jitter_seed = 1;
  }
  void TearDown() override { server_->Shutdown(); }

  UploadResult Upload(ScanSource& source) {
    ScanUploader uploader(*client_, UploadTarget{"lab", "r1", "r1.run"}, options_);
    return uploader.Run(source);
  }

  FakeIngest service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<Client> client_;
  UploadOptions options_;
};

TEST_F(ScanUploaderTest, UploadsEveryScanOnceAndChunksLargeOnes) {
  TestSource source(40, 200);
  size_t last_done = 0;
  options_.on_progress = [&](const UploadProgress& p) {
    EXPECT_GE(p.done, last_done);
    EXPECT_EQ(p.total, 40u);
    last_done = p.done;
  };
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_TRUE(result.summary.complete());
  EXPECT_EQ(result.summary.acked, 40u);
  EXPECT_EQ(result.summary.duplicates, 0u);
  EXPECT_EQ(result.summary.retries, 0u);
  EXPECT_EQ(result.summary.bytes_acked, result.summary.bytes_sent);
  EXPECT_EQ(last_done, 40u);
  EXPECT_EQ(service_.stored_, 40);
  EXPECT_EQ(service_.sessions_["r1.run"].seqs.size(), 40u);
  EXPECT_EQ(*service_.sessions_["r1.run"].seqs.begin(), 1u);

  // One scan of ~400k random points is well over 1 MiB.
  TestSource big(1, 400'000);
  options_.on_progress = nullptr;
  ScanUploader uploader(*client_, UploadTarget{"lab", "r1", "r1.big"}, options_);
  const UploadResult big_result = uploader.Run(big);
  ASSERT_TRUE(big_result.status.ok()) << big_result.status;
  EXPECT_GT(big_result.summary.bytes_sent, kMaxChunkBytes);
  EXPECT_EQ(service_.chunked_scans_, 1);
}

// A scan's own sensor kind overrides UploadOptions::sensor_kind (a camera's frames and a planar
// laser's scans in one session); the laser's scans are quantised finer.
TEST_F(ScanUploaderTest, PerScanSensorKindOverridesTheOptions) {
  TestSource source(6, 50);
  source.odd_planar_laser_ = true;
  options_.sensor_kind = SensorKind::kTofCamera;
  ASSERT_LT(options_.encode.quantization_bits, kDefaultPlanarLaserQuantizationBits);
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  ASSERT_EQ(service_.sensor_kinds_.size(), 6u);
  for (uint64_t seq = 1; seq <= 6; ++seq) {
    EXPECT_EQ(service_.sensor_kinds_[seq],
              seq % 2 == 0 ? v1::SENSOR_KIND_LIDAR_2D_PLANAR : v1::SENSOR_KIND_TOF_CAMERA)
        << "seq " << seq;
    EXPECT_EQ(service_.quantization_bits_[seq],
              seq % 2 == 0 ? static_cast<uint32_t>(kDefaultPlanarLaserQuantizationBits)
                           : static_cast<uint32_t>(options_.encode.quantization_bits))
        << "seq " << seq;
  }
}

TEST_F(ScanUploaderTest, ResumesAfterTheServerDropsTheStream) {
  service_.drop_after_storing_ = 7;  // scan 7 is stored, its ack never arrives
  TestSource source(20, 100);
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_TRUE(result.summary.complete());
  EXPECT_EQ(result.summary.retries, 1u);
  EXPECT_EQ(result.summary.acked, 19u);
  EXPECT_EQ(result.summary.skipped_by_resume, 1u);
  EXPECT_EQ(result.summary.duplicates, 0u);
  EXPECT_EQ(service_.stored_, 20);
}

TEST_F(ScanUploaderTest, ReRunSendsNothing) {
  TestSource source(10, 100);
  ASSERT_TRUE(Upload(source).status.ok());
  TestSource again(10, 100);
  const UploadResult result = Upload(again);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_EQ(result.summary.skipped_by_resume, 10u);
  EXPECT_EQ(result.summary.resumed_from_seq, 10u);
  EXPECT_EQ(result.summary.scans_sent, 0u);
  EXPECT_EQ(again.gets_, 0u);
  EXPECT_EQ(service_.stored_, 10);
}

TEST_F(ScanUploaderTest, DuplicateAcksAreCounted) {
  TestSource source(5, 100);
  ASSERT_TRUE(Upload(source).status.ok());
  service_.forget_state_ = true;
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_EQ(result.summary.duplicates, 5u);
  EXPECT_EQ(service_.stored_, 5);
}

TEST_F(ScanUploaderTest, NonRetryableErrorNamesTheScan) {
  service_.reject_seq_ = 3;
  TestSource source(10, 100);
  const UploadResult result = Upload(source);
  EXPECT_EQ(result.status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(result.status.message(), HasSubstr("scan seq 3 (scan2.pcd)"));
  EXPECT_THAT(result.status.message(), HasSubstr("quaternion not unit"));
  EXPECT_EQ(result.failed_seq, 3u);
  EXPECT_EQ(result.summary.acked, 2u);
  EXPECT_EQ(result.summary.retries, 0u);
  EXPECT_FALSE(result.summary.complete());
}

TEST_F(ScanUploaderTest, AScanRefusedByAQuotaIsSentAgainAfterTheHint) {
  service_.quota_seq_ = 4;
  service_.quota_refusals_ = 2;
  service_.quota_retry_after_ms_ = 30;
  TestSource source(10, 100);
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_TRUE(result.summary.complete());
  EXPECT_EQ(result.summary.retries, 2u);
  EXPECT_EQ(service_.stored_, 10);
}

// A wait beyond give_up_without_progress (bytes per day: hours) is not slept through: the upload
// stops at the refused scan with the server's status.
TEST_F(ScanUploaderTest, AQuotaThatFreesOnlyAfterTheGiveUpStopsTheUploadAtOnce) {
  service_.quota_seq_ = 4;
  service_.quota_refusals_ = 1;
  service_.quota_retry_after_ms_ = 3'600'000;
  TestSource source(10, 100);
  const UploadResult result = Upload(source);
  EXPECT_EQ(result.status.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_THAT(result.status.message(),
              HasSubstr("scan seq 4 (scan3.pcd): token t is over its rate"));
  EXPECT_THAT(result.status.message(),
              HasSubstr("(not retried: the wait is longer than the 60 s the upload waits without "
                        "progress)"));
  EXPECT_EQ(result.failed_seq, 4u);
  EXPECT_EQ(result.summary.acked, 3u);
  EXPECT_EQ(result.summary.retries, 0u);
  EXPECT_EQ(service_.stored_, 3);
}

TEST_F(ScanUploaderTest, SourceErrorStopsAfterDrainingAcks) {
  TestSource source(10, 100);
  source.fail_index_ = 5;
  const UploadResult result = Upload(source);
  EXPECT_EQ(result.status.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(result.status.message(), HasSubstr("scan seq 6"));
  EXPECT_EQ(result.summary.acked, 5u);
  EXPECT_EQ(service_.stored_, 5);
}

TEST_F(ScanUploaderTest, SessionOfAnotherRobotIsRefused) {
  TestSource source(2, 100);
  ASSERT_TRUE(Upload(source).status.ok());
  ScanUploader uploader(*client_, UploadTarget{"lab", "r2", "r1.run"}, options_);
  const UploadResult result = uploader.Run(source);
  EXPECT_EQ(result.status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(result.status.message(), HasSubstr("belongs to robot r1"));
}

TEST(ScanUploaderNoServerTest, GivesUpWithoutProgress) {
  // A port nobody listens on: bind one, then shut it down.
  int port = 0;
  {
    FakeIngest service;
    grpc::ServerBuilder builder;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(&service);
    builder.BuildAndStart()->Shutdown();
  }
  Client client(CreateChannel("127.0.0.1:" + std::to_string(port)),
                ClientOptions{std::chrono::milliseconds(50)});
  UploadOptions options;
  options.backoff.initial_backoff = std::chrono::milliseconds(5);
  options.backoff.max_backoff = std::chrono::milliseconds(20);
  options.give_up_without_progress = std::chrono::milliseconds(400);
  ScanUploader uploader(client, UploadTarget{"lab", "r1", "s"}, options);
  TestSource source(3, 10);
  const auto start = std::chrono::steady_clock::now();
  const UploadResult result = uploader.Run(source);
  const auto elapsed = std::chrono::steady_clock::now() - start;
  EXPECT_TRUE(result.status.code() == absl::StatusCode::kUnavailable ||
              result.status.code() == absl::StatusCode::kDeadlineExceeded)
      << result.status;
  EXPECT_THAT(result.status.message(), HasSubstr("giving up"));
  EXPECT_GT(result.summary.retries, 0u);
  EXPECT_LT(elapsed, std::chrono::seconds(5));
  EXPECT_EQ(source.gets_, 0u);
}

TEST_F(ScanUploaderTest, CollectsRegistrationAcksAfterTheHalfClose) {
  service_.unregistered_seq_ = 4;
  TestSource source(12, 100);
  size_t reported = 0;
  options_.on_progress = [&](const UploadProgress& p) {
    if (p.registration != nullptr) {
      ++reported;
      EXPECT_EQ(p.registered + p.unregistered, reported);
    }
  };
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_EQ(result.summary.acked, 12u);
  EXPECT_EQ(result.summary.registered, 11u);
  EXPECT_EQ(result.summary.unregistered, 1u);
  EXPECT_EQ(result.summary.registration_unknown, 0u);
  EXPECT_EQ(reported, 12u);
  ASSERT_EQ(result.registrations.size(), 12u);
  for (size_t i = 0; i < result.registrations.size(); ++i) {
    const RegistrationResult& r = result.registrations[i];
    EXPECT_EQ(r.seq, i + 1);
    EXPECT_EQ(r.version, static_cast<int64_t>(i + 1));
    if (r.seq == 4) {
      EXPECT_EQ(r.state, ScanState::kUnregistered);
      EXPECT_EQ(r.reason, "poor fitness");
    } else {
      EXPECT_EQ(r.state, ScanState::kRegistered);
      EXPECT_NEAR(r.corrected_pose.translation.x(), 0.1 * (r.seq - 1) + 0.01, 1e-9);
    }
  }
}

TEST_F(ScanUploaderTest, InterleavedRegistrationAcksKeepTheReceivedOrder) {
  service_.interleave_ = true;
  options_.max_unacked_scans = 3;
  TestSource source(20, 100);
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_EQ(result.summary.acked, 20u);
  EXPECT_EQ(result.summary.registered, 20u);
  EXPECT_EQ(result.summary.retries, 0u);
  ASSERT_EQ(result.registrations.size(), 20u);
  EXPECT_EQ(result.registrations.back().seq, 20u);
}

TEST_F(ScanUploaderTest, WaitsForRegistrationBeyondTheAckTimeout) {
  // The results come 2.5 s after the half-close: longer than the ack timeout, within the
  // registration wait. The stream is not cancelled and not retried.
  service_.registration_delay_ = std::chrono::milliseconds(2'500);
  options_.ack_timeout = std::chrono::milliseconds(1'000);
  options_.registration_wait = std::chrono::milliseconds(5'000);
  TestSource source(5, 100);
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_EQ(result.summary.retries, 0u);
  EXPECT_EQ(result.summary.registered, 5u);
  EXPECT_EQ(result.summary.registration_unknown, 0u);
}

TEST_F(ScanUploaderTest, WithheldRegistrationAcksDoNotFailTheUpload) {
  service_.withhold_registrations_ = true;
  options_.registration_wait = std::chrono::milliseconds(1'500);
  options_.ack_timeout = std::chrono::milliseconds(1'000);
  TestSource source(4, 100);
  const auto start = std::chrono::steady_clock::now();
  const UploadResult result = Upload(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(8));
  EXPECT_TRUE(result.summary.complete());
  EXPECT_EQ(result.summary.retries, 0u);
  EXPECT_EQ(result.summary.registered, 0u);
  EXPECT_EQ(result.summary.registration_unknown, 4u);

  // Without waiting: the call is cancelled at once after the last RECEIVED ack.
  options_.wait_for_registration = false;
  options_.registration_wait = std::chrono::milliseconds(60'000);
  TestSource more(3, 100);
  ScanUploader uploader(*client_, UploadTarget{"lab", "r1", "r1.nowait"}, options_);
  const auto start2 = std::chrono::steady_clock::now();
  const UploadResult quick = uploader.Run(more);
  ASSERT_TRUE(quick.status.ok()) << quick.status;
  EXPECT_LT(std::chrono::steady_clock::now() - start2, std::chrono::seconds(5));
  EXPECT_EQ(quick.summary.registration_unknown, 3u);
}

TEST(MakeSessionIdTest, SanitisesAndTruncates) {
  EXPECT_EQ(MakeSessionId("r1", "run 2 (lab)"), "r1.run_2__lab_");
  EXPECT_EQ(MakeSessionId("r1", "a:b/c-d_e.f"), "r1.a:b/c-d_e.f");
  EXPECT_EQ(MakeSessionId("r", std::string(200, 'x')).size(), 128u);
}

}  // namespace
}  // namespace hybridmap::client
