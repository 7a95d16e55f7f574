// The gRPC handlers in-process: Ingest, Admin and Query registered on a grpc::Server with no
// listening port, called through its in-process channel by the real client library, over a real
// SQLite file and either the real engine (map workers, watch hub, reader pool; HandlersTest,
// assembled as server/hybridmapd_main.cc assembles them) or a fake registration queue
// (FakeEngineHandlersTest: the handler's side of the engine seam alone). No subprocess, so each
// RPC group's contract is checked in milliseconds; tests/e2e/ runs the same paths through the real
// process. query_fault_test.cc runs the Query handlers over a store that fails mid-answer, and
// access_handlers_test.cc the Access group behind its gate.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "client/access_client.h"
#include "client/client.h"
#include "client/scan_message.h"
#include "client/scan_uploader.h"
#include "core/content_hash.h"
#include "core/draco_codec.h"
#include "engine/map_worker.h"
#include "engine/registration_queue.h"
#include "engine/service_context.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "mapping/testing/synthetic_room.h"
#include "proto/wire.h"
#include "service/admin_service.h"
#include "service/ingest_service.h"
#include "service/query_service.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/testing/many_tiles.h"

namespace hybridmap::service {
namespace {

namespace fs = std::filesystem;

// Five LMS200 stops 0.5 m apart in the synthetic lab room, odometry exact: each registers.
constexpr int kStops = 5;

core::Pose StopPose(int i) { return mapping::testing::PlanarPose(2.0 + 0.5 * i, 2.5, 0.05 * i); }

// Stop i's odometry with `drift_m` of error along x per stop (0: exact).
core::Pose OdomPose(int i, double drift_m) {
  core::Pose odom = StopPose(i);
  odom.translation.x() += drift_m * i;
  return odom;
}

class RoomStops : public client::ScanSource {
 public:
  explicit RoomStops(double drift_m = 0.0)
      : room_(mapping::testing::MakeLabRoom()), drift_m_(drift_m) {}
  size_t size() const override { return kStops; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    client::Scan scan;
    const int i = static_cast<int>(index);
    scan.stamp_ns = 1'700'000'000'000'000'000 + int64_t{i} * 1'000'000'000;
    scan.odom_pose = OdomPose(i, drift_m_);
    scan.extrinsic.translation = {0.0, 0.0, 0.5};
    scan.cloud = mapping::testing::ScanRoom(room_, StopPose(i) * scan.extrinsic,
                                            mapping::testing::Lms200Stop(), 100 + i);
    return scan;
  }

 private:
  const mapping::testing::Room room_;
  const double drift_m_;
};

class HandlersTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("hm_handlers_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    storage::SqliteOptions sqlite;
    sqlite.path = (dir_ / "map.sqlite").string();
    sqlite.synchronous_full = false;
    backend_ = std::make_shared<storage::SqliteBackend>(sqlite);
    auto writer = backend_->OpenWriter();
    ASSERT_TRUE(writer.ok()) << writer.status();
    writer_ = std::move(*writer);
    auto reader = backend_->OpenReader();
    ASSERT_TRUE(reader.ok()) << reader.status();
    reader_ = std::move(*reader);
    context_.writer = writer_.get();
    context_.reader = reader_.get();

    QueryServiceOptions query_options;
    query_options.store = backend_;
    query_options.watch_poll_interval = std::chrono::milliseconds(20);
    auto query = QueryService::Create(&context_, query_options);
    ASSERT_TRUE(query.ok()) << query.status();
    query_ = std::move(*query);
    engine::WatchHub* hub = &query_->watch_hub();
    QueryService* queries = query_.get();  // a deleted map's caches go (as hybridmapd wires it)
    context_.maps.OnDeleted([queries](const std::string& map) { queries->ForgetMap(map); });
    engine::MapWorkerOptions worker_options;
    worker_options.store = backend_;
    worker_options.on_commit = [hub](const std::string& map, core::Version version) {
      hub->Notify(map, version);
    };
    workers_ = std::make_unique<engine::MapWorkerPool>(worker_options);
    ASSERT_TRUE(workers_->Recover(*reader_).ok());
    context_.workers = workers_.get();
    ingest_ = std::make_unique<IngestService>(&context_);
    admin_ = std::make_unique<AdminService>(&context_);

    grpc::ServerBuilder builder;  // no listening port: in-process channel only
    builder.RegisterService(ingest_.get());
    builder.RegisterService(admin_.get());
    builder.RegisterService(query_.get());
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    client_ = std::make_unique<client::Client>(server_->InProcessChannel(grpc::ChannelArguments()));
  }

  void TearDown() override {
    client_.reset();
    if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now());
    if (workers_ != nullptr) workers_->Stop();
    server_.reset();
    ingest_.reset();
    admin_.reset();
    query_.reset();
    workers_.reset();
    reader_.reset();
    writer_.reset();
    fs::remove_all(dir_);
  }

  client::UploadResult UploadStops(const std::string& map, const std::string& session,
                                   double drift_m = 0.0, const std::string& robot = "r1") {
    RoomStops source(drift_m);
    client::UploadOptions options;
    options.wait_for_registration = true;
    options.jitter_seed = 1;
    client::ScanUploader uploader(*client_, {map, robot, session}, options);
    return uploader.Run(source);
  }

  // Commits version 1 of `map` straight through the store: kBigTiles + 1 points tiles at LOD 0
  // (storage::testing::ManyTilesCommit), kBigTiles at iz -1 and one at iz -2.
  core::Version CommitBigMap(const std::string& map) {
    auto version = writer_->CommitVersion(storage::testing::ManyTilesCommit(map, kBigTiles + 1));
    EXPECT_TRUE(version.ok()) << version.status();
    return version.ok() ? *version : 0;
  }
  // The box holding exactly the kBigTiles tiles of iz -1 (8 m tiles).
  static client::BoundingBox BigBox() {
    return {Eigen::Vector3d(-8000.0, -800.0, -8.0), Eigen::Vector3d(-0.5, -0.5, -0.5)};
  }
  static constexpr int32_t kBigTiles = 100'000;  // = the documented limit of listed tiles

  // A stub without the client library: what an older client sends.
  std::unique_ptr<v1::Query::Stub> RawQuery() {
    return v1::Query::NewStub(server_->InProcessChannel(grpc::ChannelArguments()));
  }

  fs::path dir_;
  std::shared_ptr<storage::SqliteBackend> backend_;
  std::unique_ptr<storage::MapStore> writer_;
  std::unique_ptr<storage::MapStore> reader_;
  engine::ServiceContext context_;
  std::unique_ptr<QueryService> query_;
  std::unique_ptr<engine::MapWorkerPool> workers_;
  std::unique_ptr<IngestService> ingest_;
  std::unique_ptr<AdminService> admin_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<client::Client> client_;
};

TEST_F(HandlersTest, AdminCreatesListsAndRefusesWithTheRightCodes) {
  auto created = client_->CreateMap("lab", "the lab");
  ASSERT_TRUE(created.ok()) << created.status();
  EXPECT_EQ(created->map_id, "lab");

  EXPECT_EQ(client_->CreateMap("lab", "again").status().code(), absl::StatusCode::kAlreadyExists);
  const absl::Status bad = client_->CreateMap("no spaces", "").status();
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.message().find("map_id"), absl::string_view::npos) << bad.message();
  client::MapSettings unknown_method;
  unknown_method.registration_method = "sift";
  EXPECT_EQ(client_->CreateMap("lab2", "", unknown_method).status().code(),
            absl::StatusCode::kInvalidArgument);

  auto maps = client_->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  ASSERT_EQ(maps->size(), 1u);
  EXPECT_EQ((*maps)[0].map_id, "lab");
  EXPECT_EQ(client_->GetMapInfo("nowhere").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->RebuildHybrid("lab").status().code(),
            absl::StatusCode::kFailedPrecondition);  // no version yet
}

// Points of the map's LOD 0 points tiles at its latest version.
uint64_t MapPoints(const client::MapInfo& info) {
  uint64_t points = 0;
  for (const client::LayerInfo& layer : info.layers) {
    if (layer.layer == "points" && layer.lod == 0) points += layer.points;
  }
  return points;
}

// Admin.DeleteMap: the map and all of it go (store and engine); another map is untouched; the
// name made again is a new, empty map which an upload fills as it fills a fresh map (depot): no
// point the deleted map's worker held shows through. (The deleted map's run had its odometry
// 20 m off, so its points lie elsewhere: kept, they would about double the map's.)
TEST_F(HandlersTest, DeleteMapRemovesAllOfAMapAndItsNameComesBackEmpty) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  ASSERT_TRUE(client_->CreateMap("depot", "").ok());
  class Shifted : public RoomStops {
   public:
    absl::StatusOr<client::Scan> Get(size_t index) override {
      absl::StatusOr<client::Scan> scan = RoomStops::Get(index);
      if (scan.ok()) scan->odom_pose.translation.x() += 20.0;
      return scan;
    }
  } shifted;
  client::UploadOptions options;
  options.wait_for_registration = true;
  ASSERT_TRUE(
      client::ScanUploader(*client_, {"lab", "r1", "r1.lab"}, options).Run(shifted).status.ok());
  ASSERT_TRUE(UploadStops("depot", "r1.lab").status.ok());
  auto lab = client_->GetMapInfo("lab");
  auto depot = client_->GetMapInfo("depot");
  ASSERT_TRUE(lab.ok() && depot.ok());
  client::TileQuery tiles;
  tiles.map_id = "depot";
  auto depot_tiles = client_->ListTiles(tiles);
  ASSERT_TRUE(depot_tiles.ok()) << depot_tiles.status();
  tiles.map_id = "lab";
  ASSERT_TRUE(client_->ListTiles(tiles).ok());

  client::AccessClient admin(server_->InProcessChannel(grpc::ChannelArguments()));
  EXPECT_EQ(admin.DeleteMap("nowhere", false).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(admin.DeleteMap("no spaces", false).status().code(),
            absl::StatusCode::kInvalidArgument);
  absl::StatusOr<client::MapDeletion> deleted = admin.DeleteMap("lab", false);
  ASSERT_TRUE(deleted.ok()) << deleted.status();
  EXPECT_EQ(deleted->scans, static_cast<uint64_t>(kStops));
  EXPECT_EQ(deleted->sessions, 1u);
  EXPECT_EQ(deleted->versions, static_cast<uint64_t>(lab->version));
  EXPECT_GT(deleted->tile_rows, 0u);
  EXPECT_EQ(deleted->open_streams + deleted->pending_scans, 0u);

  EXPECT_EQ(client_->GetMapInfo("lab").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->ListTiles(tiles).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(admin.DeleteMap("lab", false).status().code(), absl::StatusCode::kNotFound);
  auto depot_after = client_->GetMapInfo("depot");
  ASSERT_TRUE(depot_after.ok());
  EXPECT_EQ(depot_after->scans, depot->scans);
  EXPECT_EQ(depot_after->version, depot->version);
  EXPECT_EQ(depot_after->points, depot->points);
  tiles.map_id = "depot";
  auto depot_tiles_after = client_->ListTiles(tiles);
  ASSERT_TRUE(depot_tiles_after.ok());
  ASSERT_EQ(depot_tiles_after->tiles.size(), depot_tiles->tiles.size());
  for (size_t i = 0; i < depot_tiles->tiles.size(); ++i) {
    EXPECT_EQ(depot_tiles_after->tiles[i].content_hash, depot_tiles->tiles[i].content_hash);
  }

  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  auto empty = client_->GetMapInfo("lab");
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->scans, 0u);
  EXPECT_EQ(empty->version, 0);
  const client::UploadResult again = UploadStops("lab", "r1.lab");
  ASSERT_TRUE(again.status.ok()) << again.status;
  EXPECT_EQ(again.summary.skipped_by_resume, 0u) << "the session starts afresh";
  EXPECT_EQ(again.summary.registered, static_cast<size_t>(kStops));
  auto refilled = client_->GetMapInfo("lab");
  ASSERT_TRUE(refilled.ok());
  EXPECT_EQ(refilled->scans, depot->scans);
  EXPECT_EQ(refilled->registered, depot->registered);
  // The same run into two fresh maps: the same points but for a few voxels (batching).
  EXPECT_NEAR(static_cast<double>(MapPoints(*refilled)), static_cast<double>(MapPoints(*depot)),
              0.001 * static_cast<double>(MapPoints(*depot)))
      << "the deleted map's points show through";
  EXPECT_GE(lab->bounds_min.x(), depot->bounds_max.x()) << "the two runs' tiles overlap";
  EXPECT_NEAR(refilled->bounds_min.x(), depot->bounds_min.x(), 1e-6);
}

// One scan of `map` as the stream's messages (a few points 2 m ahead).
std::vector<v1::ScanUpload> OneScan(const std::string& map, const std::string& session,
                                    uint64_t seq) {
  core::PointCloud cloud;
  for (int i = 0; i < 500; ++i) {
    cloud.points.emplace_back(2.0f, 0.01f * static_cast<float>(i), 0.5f);
  }
  absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(cloud, {});
  EXPECT_TRUE(encoded.ok()) << encoded.status();
  client::ScanHeaderFields fields;
  fields.map_id = map;
  fields.robot_id = "r1";
  fields.session_id = session;
  fields.seq = seq;
  fields.stamp_ns = 1'700'000'000'000'000'000 + static_cast<int64_t>(seq);
  fields.sensor_kind = v1::SENSOR_KIND_TOF_CAMERA;
  auto uploads = client::BuildScanUploads(fields, encoded.value_or(core::EncodedCloud{}));
  EXPECT_TRUE(uploads.ok()) << uploads.status();
  return uploads.value_or(std::vector<v1::ScanUpload>{});
}

// While a stream has the map open, DeleteMap refuses (FAILED_PRECONDITION) unless forced;
// forced, the stream's next scan ends it with NOT_FOUND, cleanly, and nothing of it is stored
// in the map made again under the name. ListSessions shows the session open, then gone.
TEST_F(HandlersTest, DeleteMapRefusesWhileAStreamIsOpenAndForcedEndsItNotFound) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  auto ingest = v1::Ingest::NewStub(server_->InProcessChannel(grpc::ChannelArguments()));
  grpc::ClientContext stream_context;
  auto stream = ingest->StreamScans(&stream_context);
  for (const v1::ScanUpload& message : OneScan("lab", "r1.open", 1)) {
    ASSERT_TRUE(stream->Write(message));
  }
  v1::ScanAck ack;
  ASSERT_TRUE(stream->Read(&ack));
  EXPECT_EQ(ack.state(), v1::SCAN_STATE_RECEIVED);

  client::AccessClient admin(server_->InProcessChannel(grpc::ChannelArguments()));
  absl::StatusOr<std::vector<client::SessionSummary>> sessions = admin.ListSessions("lab");
  ASSERT_TRUE(sessions.ok()) << sessions.status();
  ASSERT_EQ(sessions->size(), 1u);
  EXPECT_EQ((*sessions)[0].session_id, "r1.open");
  EXPECT_TRUE((*sessions)[0].open);
  EXPECT_EQ((*sessions)[0].scans, 1u);

  // A watcher of the map: it ends NOT_FOUND with the deletion, not at the end of its 20 s.
  absl::Status watched;
  std::thread watcher([&] {
    client::WatchQuery watch;
    watch.map_id = "lab";
    watch.start_at_latest = true;
    watch.duration = std::chrono::seconds(20);
    watched = client_->WatchMap(watch, [](const client::MapEvent&) { return true; });
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // subscribed by now, mostly
  const auto deleting = std::chrono::steady_clock::now();
  const absl::Status refused = admin.DeleteMap("lab", false).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition) << refused;
  EXPECT_NE(refused.message().find("1 open ingest stream"), absl::string_view::npos) << refused;
  ASSERT_TRUE(client_->GetMapInfo("lab").ok());
  absl::StatusOr<client::MapDeletion> forced = admin.DeleteMap("lab", true);
  ASSERT_TRUE(forced.ok()) << forced.status();
  EXPECT_EQ(forced->open_streams, 1u);
  EXPECT_EQ(forced->scans, 1u);
  watcher.join();
  EXPECT_EQ(watched.code(), absl::StatusCode::kNotFound) << watched;
  EXPECT_LT(std::chrono::steady_clock::now() - deleting, std::chrono::seconds(10));
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());  // the name again, before the stream goes on

  for (const v1::ScanUpload& message : OneScan("lab", "r1.open", 2)) stream->Write(message);
  stream->WritesDone();
  while (stream->Read(&ack)) {
  }
  const grpc::Status ended = stream->Finish();
  EXPECT_EQ(ended.error_code(), grpc::StatusCode::NOT_FOUND) << ended.error_message();
  EXPECT_NE(ended.error_message().find("was deleted while this stream uploaded to it"),
            std::string::npos)
      << ended.error_message();
  auto info = client_->GetMapInfo("lab");
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->scans, 0u) << "the old stream wrote into the new map";
  sessions = admin.ListSessions("lab");
  ASSERT_TRUE(sessions.ok());
  EXPECT_TRUE(sessions->empty());
}

// ListSessions: every session of every map (or of one), ordered by map then session, with its
// robot and its scans by registration state; paged without loss or repetition; its checks name
// the field.
TEST_F(HandlersTest, ListSessionsPagesEverySessionWithItsCounts) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  ASSERT_TRUE(client_->CreateMap("depot", "").ok());
  ASSERT_TRUE(UploadStops("lab", "r1.b").status.ok());
  ASSERT_TRUE(UploadStops("lab", "r2.a", 0.0, "r2").status.ok());
  ASSERT_TRUE(UploadStops("depot", "r1.c").status.ok());
  client::AccessClient admin(server_->InProcessChannel(grpc::ChannelArguments()));
  for (const uint32_t page : {0u, 1u, 2u}) {
    absl::StatusOr<std::vector<client::SessionSummary>> all = admin.ListSessions("", page);
    ASSERT_TRUE(all.ok()) << all.status();
    ASSERT_EQ(all->size(), 3u) << "page " << page;
    const std::vector<std::pair<std::string, std::string>> order = {
        {"depot", "r1.c"}, {"lab", "r1.b"}, {"lab", "r2.a"}};
    for (size_t i = 0; i < order.size(); ++i) {
      const client::SessionSummary& s = (*all)[i];
      EXPECT_EQ(std::make_pair(s.map_id, s.session_id), order[i]) << "page " << page;
      EXPECT_EQ(s.robot_id, i == 2 ? "r2" : "r1");
      EXPECT_FALSE(s.open);
      EXPECT_EQ(s.scans, static_cast<uint64_t>(kStops));
      EXPECT_EQ(s.registered + s.unregistered + s.pending, s.scans);
      EXPECT_EQ(s.registered, static_cast<uint64_t>(kStops));
      EXPECT_EQ(s.last_seq, static_cast<uint64_t>(kStops));
      EXPECT_LT(s.first_stamp_ns, s.last_stamp_ns);
    }
  }
  absl::StatusOr<std::vector<client::SessionSummary>> lab = admin.ListSessions("lab");
  ASSERT_TRUE(lab.ok());
  EXPECT_EQ(lab->size(), 2u);
  EXPECT_EQ(admin.ListSessions("nowhere").status().code(), absl::StatusCode::kNotFound);

  auto raw = v1::Admin::NewStub(server_->InProcessChannel(grpc::ChannelArguments()));
  for (const auto& [request, says] : std::vector<std::pair<std::string, std::string>>{
           {"max", "max_sessions 10001 is over"}, {"token", "page_token"}}) {
    grpc::ClientContext context;
    v1::ListSessionsRequest r;
    if (request == "max") r.set_max_sessions(10'001);
    if (request == "token") r.set_page_token("no slash");
    v1::ListSessionsResponse out;
    const grpc::Status s = raw->ListSessions(&context, r, &out);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << request;
    EXPECT_NE(s.error_message().find(says), std::string::npos) << s.error_message();
  }
}

TEST_F(HandlersTest, IngestStoresRegistersAndResumes) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  const client::UploadResult first = UploadStops("lab", "r1.run");
  ASSERT_TRUE(first.status.ok()) << first.status;
  EXPECT_EQ(first.summary.acked, static_cast<size_t>(kStops));
  EXPECT_EQ(first.summary.registered, static_cast<size_t>(kStops));

  auto state = client_->GetSessionState("lab", "r1.run");
  ASSERT_TRUE(state.ok()) << state.status();
  EXPECT_TRUE(state->exists);
  EXPECT_EQ(state->robot_id, "r1");
  EXPECT_EQ(state->last_seq, static_cast<uint64_t>(kStops));

  // The same run again resumes after the last stored seq: nothing is sent or stored twice.
  const client::UploadResult again = UploadStops("lab", "r1.run");
  ASSERT_TRUE(again.status.ok()) << again.status;
  EXPECT_EQ(again.summary.skipped_by_resume, static_cast<size_t>(kStops));
  EXPECT_EQ(again.summary.scans_sent, 0u);
  auto info = client_->GetMapInfo("lab");
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->scans, static_cast<uint64_t>(kStops));

  // Into a map that does not exist: NOT_FOUND, nothing stored.
  const client::UploadResult missing = UploadStops("nowhere", "r1.run");
  EXPECT_EQ(missing.status.code(), absl::StatusCode::kNotFound) << missing.status;
}

TEST_F(HandlersTest, QueryAnswersAtOneVersionWithTheStoredTilesAndPoses) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  const client::UploadResult upload = UploadStops("lab", "r1.run");
  ASSERT_TRUE(upload.status.ok()) << upload.status;
  ASSERT_EQ(upload.summary.registered, static_cast<size_t>(kStops));

  client::TileQuery tiles_query;
  tiles_query.map_id = "lab";
  auto tiles = client_->ListTiles(tiles_query);
  ASSERT_TRUE(tiles.ok()) << tiles.status();
  ASSERT_GT(tiles->version, 0);
  ASSERT_FALSE(tiles->tiles.empty());
  std::vector<core::TileKey> keys;
  for (const client::TileInfo& t : tiles->tiles) keys.push_back(t.key);
  auto fetched = client_->GetTiles("lab", keys, tiles->version);
  ASSERT_TRUE(fetched.ok()) << fetched.status();
  ASSERT_EQ(fetched->size(), keys.size());
  for (size_t i = 0; i < keys.size(); ++i) {
    EXPECT_EQ((*fetched)[i].key, keys[i]);
    EXPECT_EQ((*fetched)[i].content_hash, tiles->tiles[i].content_hash);
    EXPECT_EQ((*fetched)[i].parts.size(), tiles->tiles[i].parts);
  }

  client::TrajectoryQuery trajectory_query;
  trajectory_query.map_id = "lab";
  auto trajectory = client_->GetTrajectory(trajectory_query);
  ASSERT_TRUE(trajectory.ok()) << trajectory.status();
  ASSERT_EQ(trajectory->poses.size(), static_cast<size_t>(kStops));
  for (int i = 0; i < kStops; ++i) {
    const client::TrajectoryPose& p = trajectory->poses[static_cast<size_t>(i)];
    EXPECT_EQ(p.seq, static_cast<uint64_t>(i + 1));
    EXPECT_EQ(p.state, client::ScanState::kRegistered);
    // Exact odometry in a room the scans see whole: registration keeps the pose within 2 cm.
    EXPECT_LT((p.pose.translation - StopPose(i).translation).norm(), 0.02) << "seq " << p.seq;
  }

  // A robot of the map, and one that has not uploaded yet (an empty trajectory, by contract).
  trajectory_query.robot_id = "r1";
  auto of_r1 = client_->GetTrajectory(trajectory_query);
  ASSERT_TRUE(of_r1.ok()) << of_r1.status();
  EXPECT_EQ(of_r1->poses.size(), static_cast<size_t>(kStops));
  trajectory_query.robot_id = "r9";
  auto of_r9 = client_->GetTrajectory(trajectory_query);
  ASSERT_TRUE(of_r9.ok()) << of_r9.status();
  EXPECT_TRUE(of_r9->poses.empty());
  EXPECT_EQ(of_r9->version, trajectory->version);

  tiles_query.map_id = "nowhere";
  EXPECT_EQ(client_->ListTiles(tiles_query).status().code(), absl::StatusCode::kNotFound);
  tiles_query.map_id = "lab";
  tiles_query.version = tiles->version + 100;
  EXPECT_EQ(client_->ListTiles(tiles_query).status().code(), absl::StatusCode::kOutOfRange);
  tiles_query.version = 0;
  tiles_query.lod = 9;
  EXPECT_EQ(client_->ListTiles(tiles_query).status().code(), absl::StatusCode::kInvalidArgument);
}

// Answers above the 4 MiB message limit (issue 22): a listing of 100 000 tiles (~6.3 MB), their
// diff and a watch event of 100 001 keys (~4.5 MB) arrive whole through the client library (the
// streamed forms), equal to the store's; the unary forms refuse them with RESOURCE_EXHAUSTED
// naming the streamed form (never the transport's "larger than max"); 100 001 tiles or changes
// reach the documented limit of 100 000 with its documented error.
TEST_F(HandlersTest, TileListsAndDiffsAboveFourMebibytesArriveWholeAndTheLimitIsReachable) {
  ASSERT_TRUE(client_->CreateMap("big", "").ok());
  const core::Version version = CommitBigMap("big");
  ASSERT_EQ(version, 1);
  storage::TileBox box;
  box.min_iz = box.max_iz = -1;
  auto stored = writer_->ListTiles("big", core::Layer::kPoints, 0, version, box);
  ASSERT_TRUE(stored.ok()) << stored.status();
  ASSERT_EQ(stored->size(), static_cast<size_t>(kBigTiles));

  client::TileQuery query;
  query.map_id = "big";
  query.bbox = BigBox();
  auto listed = client_->ListTiles(query);
  ASSERT_TRUE(listed.ok()) << listed.status();
  EXPECT_EQ(listed->version, version);
  ASSERT_EQ(listed->tiles.size(), stored->size());
  // The hash of the content hashes in order, and every key.
  const auto chain = [](uint64_t hash, uint64_t state) {
    return core::Fnv1a64(absl::string_view(reinterpret_cast<const char*>(&hash), sizeof(hash)),
                         state);
  };
  uint64_t listed_hash = core::kFnv1a64Offset, stored_hash = core::kFnv1a64Offset;
  for (size_t i = 0; i < stored->size(); ++i) {
    ASSERT_EQ(listed->tiles[i].key, (*stored)[i].key) << i;
    listed_hash = chain(listed->tiles[i].content_hash, listed_hash);
    stored_hash = chain((*stored)[i].content_hash, stored_hash);
  }
  EXPECT_EQ(listed_hash, stored_hash);

  // The unary form: the same answer does not fit one message.
  std::unique_ptr<v1::Query::Stub> raw = RawQuery();
  v1::ListTilesRequest request;
  request.set_map_id("big");
  wire::ToProto(BigBox().min, request.mutable_bbox()->mutable_min());
  wire::ToProto(BigBox().max, request.mutable_bbox()->mutable_max());
  {
    grpc::ClientContext context;
    v1::ListTilesResponse response;
    const grpc::Status s = raw->ListTiles(&context, request, &response);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
    EXPECT_NE(s.error_message().find("use ListTilesStream"), std::string::npos)
        << s.error_message();
    EXPECT_NE(s.error_message().find("4 MiB message limit"), std::string::npos)
        << s.error_message();
  }
  // The whole map is 100 001 tiles: the documented limit, through the stream too.
  query.bbox.reset();
  const absl::Status above = client_->ListTiles(query).status();
  EXPECT_EQ(above.code(), absl::StatusCode::kResourceExhausted) << above;
  EXPECT_NE(above.message().find("above the limit of 100000"), absl::string_view::npos) << above;

  // GetDiff from the empty map: 100 000 tiles added (~7 MB), then 100 001 above the limit.
  client::DiffQuery diff_query;
  diff_query.map_id = "big";
  diff_query.from_version = 0;
  diff_query.bbox = BigBox();
  diff_query.layers = {core::Layer::kPoints};
  auto diff = client_->GetDiff(diff_query);
  ASSERT_TRUE(diff.ok()) << diff.status();
  ASSERT_EQ(diff->tiles.size(), stored->size());
  for (size_t i = 0; i < stored->size(); ++i) {
    ASSERT_EQ(diff->tiles[i].key, (*stored)[i].key) << i;
    ASSERT_EQ(diff->tiles[i].kind, client::ChangeKind::kAdded) << i;
    ASSERT_EQ(diff->tiles[i].to_hash, (*stored)[i].content_hash) << i;
  }
  {
    v1::GetDiffRequest diff_request;
    diff_request.set_map_id("big");
    *diff_request.mutable_bbox() = request.bbox();
    diff_request.add_layers("points");
    grpc::ClientContext context;
    v1::MapDiff response;
    const grpc::Status s = raw->GetDiff(&context, diff_request, &response);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
    EXPECT_NE(s.error_message().find("use GetDiffStream"), std::string::npos) << s.error_message();
  }
  diff_query.bbox.reset();
  const absl::Status too_many = client_->GetDiff(diff_query).status();
  EXPECT_EQ(too_many.code(), absl::StatusCode::kResourceExhausted) << too_many;
  EXPECT_NE(too_many.message().find("above the limit of 100000"), absl::string_view::npos)
      << too_many;
}

// A watch event above 4 MiB (version 1 of a map of 100 001 tiles) reaches a watcher resuming from
// 0 whole, in several messages the client library joins; a watcher that does not accept split
// events is told so with RESOURCE_EXHAUSTED instead of failing in the transport on every retry.
// A region summary above 4 MiB likewise.
TEST_F(HandlersTest, WatchEventsAndRegionSummariesAboveFourMebibytesArriveWhole) {
  ASSERT_TRUE(client_->CreateMap("big", "").ok());
  ASSERT_EQ(CommitBigMap("big"), 1);
  auto all = writer_->ListTiles("big", core::Layer::kPoints, 0, 1);
  ASSERT_TRUE(all.ok()) << all.status();
  ASSERT_EQ(all->size(), static_cast<size_t>(kBigTiles) + 1);

  client::WatchQuery watch;
  watch.map_id = "big";
  watch.from_version = 0;
  watch.duration = std::chrono::seconds(20);
  std::vector<client::MapEvent> events;
  const absl::Status watched = client_->WatchMap(watch, [&](const client::MapEvent& e) {
    events.push_back(e);
    return false;  // the first event is all this test needs
  });
  ASSERT_TRUE(watched.ok()) << watched;
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].version, 1);
  ASSERT_EQ(events[0].changed.size(), all->size());
  for (size_t i = 0; i < all->size(); ++i) ASSERT_EQ(events[0].changed[i], (*all)[i].key) << i;
  storage::TileBox box;
  box.min_iz = box.max_iz = -1;
  auto in_box = writer_->ListTiles("big", core::Layer::kPoints, 0, 1, box);
  ASSERT_TRUE(in_box.ok()) << in_box.status();

  std::unique_ptr<v1::Query::Stub> raw = RawQuery();
  {
    v1::WatchMapRequest request;
    request.set_map_id("big");
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    std::unique_ptr<grpc::ClientReader<v1::MapEvent>> reader = raw->WatchMap(&context, request);
    v1::MapEvent event;
    EXPECT_FALSE(reader->Read(&event));
    const grpc::Status s = reader->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
    EXPECT_NE(s.error_message().find("split_events"), std::string::npos) << s.error_message();
  }

  // QueryRegion of the 100 000 tiles, none known: the summary lists them all (~6.3 MB).
  v1::QueryRegionRequest region;
  region.set_map_id("big");
  wire::ToProto(BigBox().min, region.mutable_bbox()->mutable_min());
  wire::ToProto(BigBox().max, region.mutable_bbox()->mutable_max());
  {
    grpc::ClientContext context;
    std::unique_ptr<grpc::ClientReader<v1::RegionMessage>> reader =
        raw->QueryRegion(&context, region);
    v1::RegionMessage message;
    EXPECT_FALSE(reader->Read(&message));
    const grpc::Status s = reader->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
    EXPECT_NE(s.error_message().find("split_summary"), std::string::npos) << s.error_message();
  }
  region.set_split_summary(true);
  {
    grpc::ClientContext context;
    std::unique_ptr<grpc::ClientReader<v1::RegionMessage>> reader =
        raw->QueryRegion(&context, region);
    v1::RegionMessage message;
    size_t summaries = 0, send = 0;
    bool continued = true;
    while (continued && reader->Read(&message)) {
      ASSERT_TRUE(message.has_summary());
      EXPECT_LE(message.ByteSizeLong(), size_t{1} << 20);
      for (const v1::TileInfo& info : message.summary().send()) {
        ASSERT_EQ(info.content_hash(), (*in_box)[send].content_hash) << send;
        ++send;
      }
      continued = message.summary().continued();
      ++summaries;
    }
    EXPECT_FALSE(continued);
    EXPECT_GE(summaries, 5u);
    EXPECT_EQ(send, static_cast<size_t>(kBigTiles));
    ASSERT_TRUE(reader->Read(&message));  // the parts follow the last summary
    EXPECT_TRUE(message.has_part());
    context.TryCancel();
    reader->Finish();
  }
  // The client library joins the summaries and collects every tile, hash-checked: 99 999 part
  // messages, under a deadline for all of them longer than the default 10 s (a loaded machine).
  client::ClientOptions patient;
  patient.deadline = std::chrono::seconds(90);
  client::Client client(server_->InProcessChannel(grpc::ChannelArguments()), patient);
  client::RegionQuery query;
  query.map_id = "big";
  query.bbox = BigBox();
  query.known = {{(*in_box)[0].key, (*in_box)[0].content_hash}};  // held already: not sent
  auto update = client.QueryRegion(query);
  ASSERT_TRUE(update.ok()) << update.status();
  EXPECT_EQ(update->unchanged, 1u);
  ASSERT_EQ(update->tiles.size(), in_box->size() - 1);
  for (size_t i = 0; i < update->tiles.size(); ++i) {
    ASSERT_EQ(update->tiles[i].key, (*in_box)[i + 1].key) << i;
    ASSERT_EQ(update->tiles[i].content_hash, (*in_box)[i + 1].content_hash) << i;
  }
}

// Occupancy grids above 4 MiB (2048 x 2048 cells, up to the documented 4096 x 4096) arrive whole
// through the client library in pieces; the unary form refuses them naming the stream; one cell
// more than 16 777 216 is the documented RESOURCE_EXHAUSTED.
TEST_F(HandlersTest, OccupancyGridsAboveFourMebibytesArriveWholeUpToTheDocumentedLimit) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  const client::UploadResult upload = UploadStops("lab", "r1.run");
  ASSERT_TRUE(upload.status.ok()) << upload.status;
  // 16 m square at 1/128 m: 2048 x 2048 cells, every boundary exact in binary.
  client::GridQuery query;
  query.map_id = "lab";
  query.bbox = {Eigen::Vector3d(0.0, 0.0, 0.0), Eigen::Vector3d(16.0, 16.0, 0.0)};
  query.resolution_m = 1.0 / 128;
  query.min_z = 0.3;  // walls and furniture, not the floor
  query.max_z = 1.5;
  query.max_range_m = 4.0;
  auto grid = client_->GetOccupancyGrid(query);
  ASSERT_TRUE(grid.ok()) << grid.status();
  ASSERT_EQ(grid->width, 2048u);
  ASSERT_EQ(grid->height, 2048u);
  ASSERT_EQ(grid->cells.size(), size_t{2048} * 2048);
  uint64_t occupied = 0, free = 0;
  for (const int8_t c : grid->cells) {
    occupied += c == 100 ? 1 : 0;
    free += c == 0 ? 1 : 0;
  }
  EXPECT_EQ(occupied, grid->occupied);
  EXPECT_EQ(free, grid->free);
  EXPECT_GT(occupied, 1000u);
  EXPECT_GT(free, 10000u);
  // Four bands of 512 rows, each one unary message: their obstacles are the big grid's rows.
  for (int band = 0; band < 4; ++band) {
    client::GridQuery part = query;
    part.bbox.min.y() = 4.0 * band;
    part.bbox.max.y() = 4.0 * (band + 1);
    part.bbox.max.x() = 16.0;
    auto rows = client_->GetOccupancyGrid(part);
    ASSERT_TRUE(rows.ok()) << rows.status();
    ASSERT_EQ(rows->width, 2048u);
    ASSERT_EQ(rows->height, 512u);
    const size_t offset = size_t{2048} * 512 * band;
    for (size_t i = 0; i < rows->cells.size(); ++i) {
      ASSERT_EQ(rows->cells[i] == 100, grid->cells[offset + i] == 100)
          << "band " << band << " " << i;
    }
  }

  std::unique_ptr<v1::Query::Stub> raw = RawQuery();
  v1::GetOccupancyGridRequest request;
  request.set_map_id("lab");
  wire::ToProto(query.bbox.min, request.mutable_bbox()->mutable_min());
  wire::ToProto(query.bbox.max, request.mutable_bbox()->mutable_max());
  request.set_resolution_m(query.resolution_m);
  request.set_min_z(query.min_z);
  request.set_max_z(query.max_z);
  request.set_max_range_m(query.max_range_m);
  {
    grpc::ClientContext context;
    v1::OccupancyGrid response;
    const grpc::Status s = raw->GetOccupancyGrid(&context, request, &response);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
    EXPECT_NE(s.error_message().find("use GetOccupancyGridStream"), std::string::npos)
        << s.error_message();
  }

  // The documented limit: 4096 x 4096 cells arrive, 4097 x 4096 do not.
  query.resolution_m = 1.0 / 256;
  query.max_range_m = 1.0;
  auto largest = client_->GetOccupancyGrid(query);
  ASSERT_TRUE(largest.ok()) << largest.status();
  EXPECT_EQ(largest->cells.size(), size_t{4096} * 4096);
  query.bbox.max.x() += query.resolution_m;
  const absl::Status above = client_->GetOccupancyGrid(query).status();
  EXPECT_EQ(above.code(), absl::StatusCode::kResourceExhausted) << above;
  EXPECT_NE(above.message().find("above the limit of 16777216 cells"), absl::string_view::npos)
      << above;
}

// A built-in model whose files do not fit one message (the only query answer without a streamed
// form that can) is refused with RESOURCE_EXHAUSTED naming the model, not the transport's error.
TEST_F(HandlersTest, AModelAboveFourMebibytesIsRefusedNamingIt) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  {
    std::ofstream ply(dir_ / "huge.ply", std::ios::binary);
    ply << std::string(size_t{5} << 20, 'x');  // GetModel serves the file as it is
  }
  storage::ModelRecord huge;
  huge.model_id = "huge";
  huge.class_name = "chair";
  context_.models_dir = dir_.string();
  context_.builtin_models = {huge};
  v1::GetModelRequest request;
  request.set_map_id("lab");
  request.set_model_id("huge");
  grpc::ClientContext context;
  v1::Model model;
  const grpc::Status s = RawQuery()->GetModel(&context, request, &model);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  EXPECT_NE(s.error_message().find("model \"huge\" (mesh and VRML) is 5242"), std::string::npos)
      << s.error_message();
}

// TrajectoryPose.odom_pose is the odometry as uploaded, at every version; the pose registration
// started from (the odometry re-anchored on the robot's earlier corrections) is guess_pose.
TEST_F(HandlersTest, TrajectoryOdomPoseIsTheUploadedOdometryAtEveryVersion) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  constexpr double kDriftM = 0.03;  // per stop: the re-anchored guess is 3 cm · (i - 1) from it
  const client::UploadResult upload = UploadStops("lab", "r1.run", kDriftM);
  ASSERT_TRUE(upload.status.ok()) << upload.status;
  ASSERT_EQ(upload.summary.registered, static_cast<size_t>(kStops));
  client::TrajectoryQuery query;
  query.map_id = "lab";
  query.session_id = "r1.run";
  auto first = client_->GetTrajectory(query);
  ASSERT_TRUE(first.ok()) << first.status();
  ASSERT_EQ(first->poses.size(), static_cast<size_t>(kStops));
  for (int i = 0; i < kStops; ++i) {
    const client::TrajectoryPose& p = first->poses[static_cast<size_t>(i)];
    const core::Pose uploaded = OdomPose(i, kDriftM);
    ASSERT_EQ(p.state, client::ScanState::kRegistered) << "seq " << p.seq;
    // Translation bit for bit; the quaternion as the server normalised it on intake.
    EXPECT_EQ(p.odom_pose.translation, uploaded.translation) << "seq " << p.seq;
    EXPECT_LT(p.odom_pose.rotation.angularDistance(uploaded.rotation), 1e-12) << "seq " << p.seq;
    if (i >= 2) {
      EXPECT_GT((p.guess_pose.translation - p.odom_pose.translation).norm(), 0.01)
          << "seq " << p.seq << ": the guess is re-anchored, not the odometry";
    }
    // Registration corrects the drift: the pose is near the truth, not the odometry.
    EXPECT_LT((p.pose.translation - StopPose(i).translation).norm(), 0.02) << "seq " << p.seq;
  }

  // Later versions (another robot's scans) leave every odom_pose as it was.
  const client::UploadResult other = UploadStops("lab", "r2.run", 0.0, "r2");
  ASSERT_TRUE(other.status.ok()) << other.status;
  auto later = client_->GetTrajectory(query);
  ASSERT_TRUE(later.ok()) << later.status();
  ASSERT_GT(later->version, first->version);
  ASSERT_EQ(later->poses.size(), first->poses.size());
  for (size_t i = 0; i < first->poses.size(); ++i) {
    EXPECT_EQ(later->poses[i].odom_pose.translation, first->poses[i].odom_pose.translation);
    EXPECT_EQ(later->poses[i].odom_pose.rotation.coeffs(),
              first->poses[i].odom_pose.rotation.coeffs());
  }
}

// The engine's side of ingest, faked: every job is answered at once, odd seqs registered 2 cm
// ahead of their odometry at version 100 + seq, even seqs refused.
class FakeRegistrationQueue final : public engine::RegistrationQueue {
 public:
  absl::Status Enqueue(engine::RegistrationJob job) override {
    engine::RegistrationOutcome outcome;
    outcome.scan_id = job.scan_id;
    outcome.session = job.session;
    outcome.seq = job.seq;
    outcome.registered = job.seq % 2 == 1;
    outcome.pose = job.odom_pose;
    if (outcome.registered) {
      outcome.pose.translation.x() += 0.02;
      outcome.fitness_rmse_m = 0.004;
      outcome.inlier_ratio = 0.9;
      outcome.iterations = 7;
      outcome.converged = true;
      outcome.correction_m = 0.02;
    } else {
      outcome.reason = "fake: refused";
    }
    outcome.version = 100 + static_cast<int64_t>(job.seq);
    {
      std::lock_guard<std::mutex> lock(mu_);
      jobs_.push_back(
          {job.map_name, job.robot, job.session, job.seq, job.cloud.size(), job.odom_pose});
    }
    if (job.on_done) job.on_done(outcome);
    return absl::OkStatus();
  }

  struct Seen {
    std::string map, robot, session;
    uint64_t seq;
    size_t points;
    core::Pose odom;
  };
  std::vector<Seen> jobs() {
    std::lock_guard<std::mutex> lock(mu_);
    return jobs_;
  }

 private:
  std::mutex mu_;
  std::vector<Seen> jobs_;
};

class FakeEngineHandlersTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("hm_fake_engine_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    storage::SqliteOptions sqlite;
    sqlite.path = (dir_ / "map.sqlite").string();
    sqlite.synchronous_full = false;
    auto writer = storage::SqliteMapStore::Open(sqlite);
    ASSERT_TRUE(writer.ok()) << writer.status();
    writer_ = std::move(*writer);
    context_.writer = writer_.get();
    context_.reader = writer_.get();
    context_.workers = &queue_;
    ingest_ = std::make_unique<IngestService>(&context_);
    admin_ = std::make_unique<AdminService>(&context_);
    grpc::ServerBuilder builder;
    builder.RegisterService(ingest_.get());
    builder.RegisterService(admin_.get());
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    client_ = std::make_unique<client::Client>(server_->InProcessChannel(grpc::ChannelArguments()));
  }
  void TearDown() override {
    client_.reset();
    if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now());
    server_.reset();
    ingest_.reset();
    admin_.reset();
    writer_.reset();
    fs::remove_all(dir_);
  }

  fs::path dir_;
  FakeRegistrationQueue queue_;
  std::unique_ptr<storage::MapStore> writer_;
  engine::ServiceContext context_;
  std::unique_ptr<IngestService> ingest_;
  std::unique_ptr<AdminService> admin_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<client::Client> client_;
};

TEST_F(FakeEngineHandlersTest, IngestHandsEachStoredScanToTheEngineAndAcksItsOutcome) {
  ASSERT_TRUE(client_->CreateMap("lab", "").ok());
  RoomStops source;
  client::UploadOptions options;
  options.wait_for_registration = true;
  options.jitter_seed = 1;
  client::ScanUploader uploader(*client_, {"lab", "r1", "r1.run"}, options);
  const client::UploadResult result = uploader.Run(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  EXPECT_EQ(result.summary.registered, 3u);  // seqs 1, 3, 5
  EXPECT_EQ(result.summary.unregistered, 2u);

  // The engine saw every stored scan once, decoded, with the robot and the uploaded odometry.
  const std::vector<FakeRegistrationQueue::Seen> jobs = queue_.jobs();
  ASSERT_EQ(jobs.size(), static_cast<size_t>(kStops));
  for (size_t i = 0; i < jobs.size(); ++i) {
    EXPECT_EQ(jobs[i].map, "lab");
    EXPECT_EQ(jobs[i].robot, "r1");
    EXPECT_EQ(jobs[i].session, "r1.run");
    EXPECT_EQ(jobs[i].seq, i + 1);
    EXPECT_GT(jobs[i].points, 1000u);
    EXPECT_LT((jobs[i].odom.translation - StopPose(static_cast<int>(i)).translation).norm(), 1e-9);
  }

  // Each ack carries the engine's outcome as it was given.
  ASSERT_EQ(result.registrations.size(), static_cast<size_t>(kStops));
  for (const client::RegistrationResult& r : result.registrations) {
    const core::Pose odom = StopPose(static_cast<int>(r.seq) - 1);
    EXPECT_EQ(r.version, 100 + static_cast<int64_t>(r.seq));
    if (r.seq % 2 == 1) {
      EXPECT_EQ(r.state, client::ScanState::kRegistered) << r.seq;
      EXPECT_NEAR(r.corrected_pose.translation.x(), odom.translation.x() + 0.02, 1e-9);
      EXPECT_DOUBLE_EQ(r.quality.fitness_rmse_m, 0.004);
      EXPECT_EQ(r.quality.iterations, 7);
      EXPECT_TRUE(r.quality.converged);
    } else {
      EXPECT_EQ(r.state, client::ScanState::kUnregistered) << r.seq;
      EXPECT_EQ(r.reason, "fake: refused");
      EXPECT_NEAR(r.corrected_pose.translation.x(), odom.translation.x(), 1e-9);
    }
  }
}

}  // namespace
}  // namespace hybridmap::service
