// The upload path over a store that fails under the map workers: the ingest handler and the real
// engine::MapWorkerPool in-process (a grpc::Server with no listening port), the real client
// uploader sending Draco payloads of LMS200 stops in the synthetic lab room, a real SQLite file,
// and the workers' connections wrapped in storage::testing::FaultyBackend, whose CommitVersion
// fails as a full disk makes SQLite fail (RESOURCE_EXHAUSTED). What must hold (docs/reliability.md
// "Ingest"): every acknowledged scan is committed once the store answers again, by the same
// server (no restart), exactly once; and a recovery pass commits its first scan on its own, then
// growing batches, so that a server restarted over and over still gets through its backlog.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "client/client.h"
#include "client/scan_uploader.h"
#include "engine/map_worker.h"
#include "engine/service_context.h"
#include "mapping/testing/synthetic_room.h"
#include "service/ingest_service.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/testing/faulty_map_store.h"
#include "storage/testing/test_util.h"

namespace hybridmap::service {
namespace {

constexpr char kMap[] = "lab";
constexpr double kTileEdgeM = 2.0;
// Generous: registering a few LMS200 stops takes seconds on a loaded machine.
constexpr auto kSettleTimeout = std::chrono::seconds(60);

// `count` LMS200 stops in the lab room, 0.25 m apart, the sensor 0.5 m up, odometry exact.
class LabStops final : public client::ScanSource {
 public:
  explicit LabStops(size_t count) : count_(count) {}
  size_t size() const override { return count_; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    const int i = static_cast<int>(index);
    client::Scan scan;
    scan.stamp_ns = 1'800'000'000'000'000'000 + int64_t{i} * 500'000'000;
    scan.odom_pose = mapping::testing::PlanarPose(2.0 + 0.25 * i, 2.5, 0.03 * i);
    scan.extrinsic.translation = {0.0, 0.0, 0.5};
    scan.cloud = mapping::testing::ScanRoom(room_, scan.odom_pose * scan.extrinsic,
                                            mapping::testing::Lms200Stop(), 11 + i);
    return scan;
  }

 private:
  const size_t count_;
  const mapping::testing::Room room_ = mapping::testing::MakeLabRoom();
};

// A full disk as SQLite reports it through the store (storage/sqlite: SQLITE_FULL).
absl::Status DiskFull() {
  return absl::ResourceExhaustedError(
      "sqlite:map.sqlite: commit version: database or disk is full");
}

class IngestFaultTest : public ::testing::Test {
 protected:
  void SetUp() override {
    storage::SqliteOptions sqlite;
    sqlite.path = dir_.File("map.sqlite");
    sqlite.synchronous_full = false;
    backend_ = std::make_shared<storage::SqliteBackend>(sqlite);
    absl::StatusOr<std::unique_ptr<storage::MapStore>> writer = backend_->OpenWriter();
    ASSERT_TRUE(writer.ok()) << writer.status();
    writer_ = std::move(*writer);
    storage::MapSettings settings;
    settings.tile_edge_m = kTileEdgeM;
    ASSERT_TRUE(writer_->CreateMap(kMap, "", settings).ok());
    context_.writer = context_.reader = writer_.get();
  }

  void TearDown() override { StopServer(); }

  // Serves the ingest handler; with `workers`, stored scans go to them (else they stay pending).
  void StartServer(engine::MapWorkerPool* workers) {
    context_.workers = workers;
    ingest_ = std::make_unique<IngestService>(&context_);
    grpc::ServerBuilder builder;
    builder.RegisterService(ingest_.get());
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    client_ = std::make_unique<client::Client>(server_->InProcessChannel(grpc::ChannelArguments()));
  }

  void StopServer() {
    client_.reset();
    if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now());
    server_.reset();
    ingest_.reset();
  }

  client::UploadResult Upload(size_t count) {
    client::UploadOptions options;
    options.wait_for_registration = true;
    options.jitter_seed = 1;
    LabStops stops(count);
    return client::ScanUploader(*client_, {kMap, "r1", "r1.run"}, options).Run(stops);
  }

  storage::RegistrationCounts Counts() {
    absl::StatusOr<storage::RegistrationCounts> counts = writer_->GetRegistrationCounts(kMap);
    EXPECT_TRUE(counts.ok()) << counts.status();
    return counts.value_or(storage::RegistrationCounts{});
  }

  // Waits until the store holds no scan without a result (false after kSettleTimeout).
  bool WaitUntilNonePending() {
    const auto deadline = std::chrono::steady_clock::now() + kSettleTimeout;
    while (std::chrono::steady_clock::now() < deadline) {
      if (Counts().pending == 0) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }

  // The number of scans each version holds, in version order.
  std::vector<size_t> ScansPerVersion() {
    absl::StatusOr<std::vector<storage::RegistrationRecord>> results =
        writer_->GetRegistrations(kMap, "", storage::kLatestVersion);
    EXPECT_TRUE(results.ok()) << results.status();
    std::map<core::Version, size_t> per_version;
    for (const storage::RegistrationRecord& r :
         results.value_or(std::vector<storage::RegistrationRecord>{}))
      ++per_version[r.version];
    std::vector<size_t> sizes;
    for (const auto& [version, n] : per_version) sizes.push_back(n);
    return sizes;
  }

  storage::testing::TempDir dir_;
  std::shared_ptr<storage::SqliteBackend> backend_;
  std::unique_ptr<storage::MapStore> writer_;
  const std::shared_ptr<storage::testing::FaultPlan> plan_ =
      std::make_shared<storage::testing::FaultPlan>();
  engine::ServiceContext context_;
  std::unique_ptr<IngestService> ingest_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<client::Client> client_;
};

TEST_F(IngestFaultTest, ScansAcknowledgedWhileCommitsFailAreCommittedOnceTheStoreAnswersAgain) {
  constexpr size_t kScans = 6;
  engine::MapWorkerOptions options;
  options.store = std::make_shared<storage::testing::FaultyBackend>(backend_, plan_);
  engine::MapWorkerPool workers(options);
  StartServer(&workers);
  // The first version commits; from the second on the disk is full.
  plan_->FailFrom("CommitVersion", 2, DiskFull());
  const client::UploadResult upload = Upload(kScans);
  ASSERT_TRUE(upload.status.ok()) << upload.status;
  EXPECT_EQ(upload.summary.acked, kScans);  // stored and acknowledged: they must not be lost
  ASSERT_GE(plan_->calls("CommitVersion"), 2);
  // While the disk stays full the worker keeps trying (with back-off), commits nothing.
  const int failures = plan_->failures("CommitVersion");
  const auto deadline = std::chrono::steady_clock::now() + kSettleTimeout;
  while (plan_->failures("CommitVersion") == failures &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_GT(plan_->failures("CommitVersion"), failures) << "the failed commit is not retried";
  const storage::RegistrationCounts while_full = Counts();
  EXPECT_GT(while_full.pending, 0u);
  EXPECT_EQ(while_full.registered + while_full.unregistered + while_full.pending, kScans);

  plan_->Clear();  // space is back: the same server, no restart
  ASSERT_TRUE(WaitUntilNonePending()) << Counts().pending << " acknowledged scans still pending";
  const storage::RegistrationCounts after = Counts();
  EXPECT_EQ(after.registered, kScans) << after.unregistered << " unregistered";
  size_t results = 0;
  for (size_t n : ScansPerVersion()) results += n;
  EXPECT_EQ(results, kScans);  // each scan's result once

  // The worker's memory is the store's again: scans uploaded now register onto that map.
  LabStops more(kScans + 2);
  client::UploadOptions upload_options;
  upload_options.jitter_seed = 1;
  const client::UploadResult next =
      client::ScanUploader(*client_, {kMap, "r1", "r1.run"}, upload_options).Run(more);
  ASSERT_TRUE(next.status.ok()) << next.status;
  EXPECT_EQ(next.summary.skipped_by_resume, kScans);
  EXPECT_EQ(next.summary.registered, 2u);
  StopServer();
  workers.Stop();
}

TEST_F(IngestFaultTest, RecoveryCommitsItsFirstScanAloneThenGrowingBatches) {
  constexpr size_t kScans = 10;
  StartServer(nullptr);  // stored and acknowledged, never registered: pending as after a crash
  const client::UploadResult upload = Upload(kScans);
  ASSERT_TRUE(upload.status.ok()) << upload.status;
  ASSERT_EQ(Counts().pending, kScans);
  StopServer();

  engine::MapWorkerOptions options;
  options.store = backend_;
  engine::MapWorkerPool workers(options);  // batches of up to 16 scans
  ASSERT_TRUE(workers.Recover(*writer_).ok());
  ASSERT_TRUE(WaitUntilNonePending()) << Counts().pending << " scans still pending";
  workers.Stop();
  // 1, 2, 4, then the 3 left: not one version of all 10 after registering all of them.
  EXPECT_EQ(ScansPerVersion(), (std::vector<size_t>{1, 2, 4, 3}));
  EXPECT_EQ(Counts().registered, kScans);
}

}  // namespace
}  // namespace hybridmap::service
