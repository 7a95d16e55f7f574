// The Query handlers in-process over a store that fails in the middle of an answer
// (storage::testing::FaultyMapStore behind the reader pool): a grpc::Server with no listening port,
// called through its in-process channel by raw stubs (every message an answer sent, to compare
// bytes) and by the real client library, over a real SQLite file a real upload built (the
// engine's map workers registering LMS200 stops of the synthetic lab room) plus an objects tile
// and an uploaded model written through the store. What must hold (docs/api.md "Error codes",
// docs/storage.md "Errors": the store's code reaches the caller): a store call that fails
// with UNAVAILABLE, DATA_LOSS or INTERNAL ends the call with that code and the store's message,
// never OK with part of the answer, never a crash; a paged answer sends no page; once the store
// answers again the same call sends the same bytes as before the fault. handlers_test.cc runs the
// same handlers over a store that does not fail.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "client/client.h"
#include "client/scan_uploader.h"
#include "core/draco_codec.h"
#include "core/hybrid_codec.h"
#include "engine/map_worker.h"
#include "engine/service_context.h"
#include "gmock/gmock.h"
#include "google/protobuf/text_format.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "mapping/testing/synthetic_room.h"
#include "proto/wire.h"
#include "service/ingest_service.h"
#include "service/query_service.h"
#include "service/status.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/testing/faulty_map_store.h"
#include "storage/testing/test_util.h"

namespace hybridmap::service {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr char kMap[] = "lab";
constexpr char kModel[] = "chair_a";
constexpr double kTileEdgeM = 2.0;  // the 8 × 6 m room in a few dozen tiles
constexpr int kStops = 3;
// The objects tile written through the store: objects at (2.5, 2.5) and (3.5, 2.2).
const core::TileKey kObjectsKey{core::Layer::kObjects, 0, 1, 1, 0};

core::Pose StopPose(int i) { return mapping::testing::PlanarPose(2.0 + 0.5 * i, 2.5, 0.05 * i); }

// kStops LMS200 stops in the lab room, 0.5 m apart, the sensor 0.5 m up, odometry exact.
class LabStops final : public client::ScanSource {
 public:
  size_t size() const override { return kStops; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    const int i = static_cast<int>(index);
    client::Scan scan;
    scan.stamp_ns = 1'800'000'000'000'000'000 + int64_t{i} * 500'000'000;
    scan.odom_pose = StopPose(i);
    scan.extrinsic.translation = {0.0, 0.0, 0.5};
    scan.cloud = mapping::testing::ScanRoom(room_, scan.odom_pose * scan.extrinsic,
                                            mapping::testing::Lms200Stop(), 7 + i);
    return scan;
  }

 private:
  const mapping::testing::Room room_ = mapping::testing::MakeLabRoom();
};

storage::SqliteOptions SqliteAt(const std::string& file) {
  storage::SqliteOptions sqlite;
  sqlite.path = file;
  sqlite.synchronous_full = false;
  return sqlite;
}

core::ObjectInstance Chair(const std::string& id, double x, double y) {
  core::ObjectInstance o;
  o.id = id;
  o.model_id = kModel;
  o.class_name = "chair";
  o.pose = mapping::testing::PlanarPose(x, y, 0.3);
  o.size = {0.5, 0.5, 0.9};
  o.confidence = 0.9;
  o.bbox_min = o.pose.translation - Eigen::Vector3d(0.25, 0.25, 0.0);
  o.bbox_max = o.pose.translation + Eigen::Vector3d(0.25, 0.25, 0.9);
  return o;
}

// A version that writes `objects` into the objects tile kObjectsKey (as the hybrid pass would).
storage::VersionCommit ObjectsCommit(const std::vector<core::ObjectInstance>& objects) {
  absl::StatusOr<std::string> payload = core::EncodeObjectsPayload(objects);
  EXPECT_TRUE(payload.ok()) << payload.status();
  storage::VersionCommit commit;
  commit.map_name = kMap;
  commit.cause = "test: objects";
  storage::TileWrite tile;
  tile.key = kObjectsKey;
  tile.parts.push_back({core::kHybridCodecName, core::kHybridCodecVersion,
                        static_cast<uint32_t>(objects.size()), payload.value_or("")});
  commit.put_tiles.push_back(std::move(tile));
  return commit;
}

// Uploads LabStops into map kMap through the ingest handler and the real map workers.
void UploadStops(const std::shared_ptr<storage::SqliteBackend>& backend,
                 storage::MapStore* writer) {
  engine::MapWorkerOptions worker_options;
  worker_options.store = backend;
  engine::MapWorkerPool workers(worker_options);
  engine::ServiceContext context;
  context.writer = context.reader = writer;
  context.workers = &workers;
  IngestService ingest(&context);
  grpc::ServerBuilder builder;
  builder.RegisterService(&ingest);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  ASSERT_NE(server, nullptr);
  client::Client client(server->InProcessChannel(grpc::ChannelArguments()));
  client::UploadOptions options;
  options.wait_for_registration = true;
  options.jitter_seed = 1;
  LabStops stops;
  const client::UploadResult upload =
      client::ScanUploader(client, {kMap, "r1", "r1.run"}, options).Run(stops);
  server->Shutdown(std::chrono::system_clock::now());
  workers.Stop();
  ASSERT_TRUE(upload.status.ok()) << upload.status;
  ASSERT_EQ(upload.summary.registered, static_cast<size_t>(kStops));
}

// The database every test copies: map kMap with the registered stops, then a version with the
// objects tile and the uploaded model kModel.
void BuildMap(const std::string& file) {
  auto backend = std::make_shared<storage::SqliteBackend>(SqliteAt(file));
  absl::StatusOr<std::unique_ptr<storage::MapStore>> writer = backend->OpenWriter();
  ASSERT_TRUE(writer.ok()) << writer.status();
  storage::MapSettings settings;
  settings.tile_edge_m = kTileEdgeM;
  ASSERT_TRUE((*writer)->CreateMap(kMap, "", settings).ok());
  UploadStops(backend, writer->get());
  if (::testing::Test::HasFatalFailure()) return;
  absl::StatusOr<core::Version> objects = (*writer)->CommitVersion(
      ObjectsCommit({Chair("chair-1", 2.5, 2.5), Chair("chair-2", 3.5, 2.2)}));
  ASSERT_TRUE(objects.ok()) << objects.status();
  storage::ModelRecord model;
  model.model_id = kModel;
  model.class_name = "chair";
  model.vertices = 3;
  model.triangles = 1;
  model.size_m = {0.5, 0.5, 0.9};
  model.mesh = "ply\nformat ascii 1.0\nelement vertex 3\n...";  // the store keeps it as given
  ASSERT_TRUE((*writer)->PutModel(kMap, model, false).ok());
}

// What one call answered: its status and every message it sent, serialised, in order.
struct Answer {
  grpc::Status status;
  std::vector<std::string> messages;
};

template <typename Request, typename Response>
Answer Unary(v1::Query::Stub& stub,
             grpc::Status (v1::Query::Stub::*rpc)(grpc::ClientContext*, const Request&, Response*),
             const Request& request) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  Response response;
  Answer answer;
  answer.status = (stub.*rpc)(&context, request, &response);
  if (answer.status.ok()) answer.messages.push_back(response.SerializeAsString());
  return answer;
}

template <typename Request, typename Response>
Answer Streamed(v1::Query::Stub& stub,
                std::unique_ptr<grpc::ClientReader<Response>> (v1::Query::Stub::*rpc)(
                    grpc::ClientContext*, const Request&),
                const Request& request) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  std::unique_ptr<grpc::ClientReader<Response>> reader = (stub.*rpc)(&context, request);
  Answer answer;
  Response message;
  while (reader->Read(&message)) answer.messages.push_back(message.SerializeAsString());
  answer.status = reader->Finish();
  return answer;
}

// One RPC under a fault: the store call that fails, from its nth call in the answer, and the
// call made two ways (the raw stub, and the client library or the RPC's other form).
struct Case {
  std::string rpc;
  std::string fails;  // a FaultPlan method name
  int nth = 1;
  // The raw form streams tile parts, so the parts before the failing read have gone out (the
  // status after them is what says the answer is incomplete); every other form sends nothing.
  bool parts_before_error = false;
  std::function<Answer()> raw;
  std::function<absl::Status()> library;
};

// The failure a store reports, naming the call (as the SQLite store names its file and statement).
absl::Status StoreFault(absl::StatusCode code, const std::string& method) {
  return absl::Status(code, "sqlite:map.sqlite: " + method + ": injected fault");
}

class QueryFaultTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    built_ = new storage::testing::TempDir();
    BuildMap(built_->File("building.sqlite"));  // every connection closed: no WAL beside it
    if (HasFatalFailure()) return;              // no map.sqlite: every test fails in SetUp
    ASSERT_FALSE(fs::exists(built_->File("building.sqlite-wal")));
    fs::rename(built_->File("building.sqlite"), built_->File("map.sqlite"));
  }
  static void TearDownTestSuite() { delete built_; }

  void SetUp() override {
    ASSERT_TRUE(fs::exists(built_->File("map.sqlite"))) << "the map was not built";
    fs::copy_file(built_->File("map.sqlite"), dir_.File("map.sqlite"));
    auto backend = std::make_shared<storage::SqliteBackend>(SqliteAt(dir_.File("map.sqlite")));
    absl::StatusOr<std::unique_ptr<storage::MapStore>> writer = backend->OpenWriter();
    ASSERT_TRUE(writer.ok()) << writer.status();
    writer_ = std::move(*writer);
    context_.writer = context_.reader = writer_.get();
    QueryServiceOptions options;
    options.store = std::make_shared<storage::testing::FaultyBackend>(backend, plan_);
    options.reader_connections = 2;
    options.tile_cache_bytes = 0;  // every tile read reaches the store
    options.watch_poll_interval = std::chrono::milliseconds(20);
    absl::StatusOr<std::unique_ptr<QueryService>> query = QueryService::Create(&context_, options);
    ASSERT_TRUE(query.ok()) << query.status();
    query_ = std::move(*query);
    grpc::ServerBuilder builder;  // no listening port: in-process channel only
    builder.RegisterService(query_.get());
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    std::shared_ptr<grpc::Channel> channel = server_->InProcessChannel(grpc::ChannelArguments());
    client_ = std::make_unique<client::Client>(channel);
    raw_ = v1::Query::NewStub(channel);
    client::TileQuery points;
    points.map_id = kMap;
    absl::StatusOr<client::TileList> listed = client_->ListTiles(points);
    ASSERT_TRUE(listed.ok()) << listed.status();
    ASSERT_GE(listed->tiles.size(), 6u);
    for (const client::TileInfo& tile : listed->tiles) keys_.push_back(tile.key);
  }

  void TearDown() override {
    client_.reset();
    raw_.reset();
    if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now());
    server_.reset();
    query_.reset();
    writer_.reset();
  }

  std::vector<Case> TileCases();
  std::vector<Case> AnswerCases();

  // Before the fault, under it (the raw form, then the other), after it: see the file comment.
  void ExpectFaultPassedOn(const Case& c, absl::StatusCode code) {
    const absl::Status fault = StoreFault(code, c.fails);
    SCOPED_TRACE(c.rpc + ", " + c.fails + " failing from call " + std::to_string(c.nth) + ": " +
                 fault.ToString());
    const Answer before = c.raw();
    ASSERT_TRUE(before.status.ok()) << before.status.error_message();
    ASSERT_FALSE(before.messages.empty());

    plan_->FailFrom(c.fails, c.nth, fault);
    const Answer during = c.raw();
    EXPECT_EQ(plan_->failures(c.fails), 1) << "the fault was not reached once";
    EXPECT_EQ(during.status.error_code(), static_cast<grpc::StatusCode>(code))
        << during.status.error_message();
    EXPECT_THAT(during.status.error_message(), HasSubstr(fault.message()));
    if (c.parts_before_error) {
      EXPECT_GT(during.messages.size(), 0u) << "the fault was not in the middle of the stream";
      EXPECT_LT(during.messages.size(), before.messages.size());
    } else {
      EXPECT_EQ(during.messages.size(), 0u);
    }

    plan_->FailFrom(c.fails, c.nth, fault);  // counted afresh
    const absl::Status library = c.library();
    EXPECT_EQ(plan_->failures(c.fails), 1) << "the fault was not reached once";
    EXPECT_EQ(library.code(), code) << library;
    EXPECT_THAT(std::string(library.message()), HasSubstr(fault.message()));

    plan_->Clear();
    const Answer after = c.raw();
    ASSERT_TRUE(after.status.ok()) << after.status.error_message();
    EXPECT_TRUE(after.messages == before.messages) << "not the bytes answered before the fault";
    const absl::Status again = c.library();
    EXPECT_TRUE(again.ok()) << again;
  }

  static storage::testing::TempDir* built_;  // the map every test copies
  storage::testing::TempDir dir_;
  std::shared_ptr<storage::testing::FaultPlan> plan_ =
      std::make_shared<storage::testing::FaultPlan>();
  std::unique_ptr<storage::MapStore> writer_;  // the real store, not faulty
  engine::ServiceContext context_;
  std::unique_ptr<QueryService> query_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<client::Client> client_;
  std::unique_ptr<v1::Query::Stub> raw_;
  std::vector<core::TileKey> keys_;  // the LOD 0 points tiles, in order
};

storage::testing::TempDir* QueryFaultTest::built_ = nullptr;

// The RPCs that stream tiles or list them.
std::vector<Case> QueryFaultTest::TileCases() {
  v1::ListTilesRequest list;
  list.set_map_id(kMap);
  client::TileQuery list_query;
  list_query.map_id = kMap;
  v1::GetTilesRequest get;
  get.set_map_id(kMap);
  const std::vector<core::TileKey> three(keys_.begin(), keys_.begin() + 3);
  for (const core::TileKey& key : three) wire::ToProto(key, get.add_keys());
  v1::QueryRegionRequest region;
  region.set_map_id(kMap);
  region.set_split_summary(true);
  client::RegionQuery region_query;
  region_query.map_id = kMap;
  v1::Query::Stub* q = raw_.get();
  using S = v1::Query::Stub;
  return {
      // The listing, after the snapshot began.
      {"ListTiles", "Snapshot.ListTiles", 1, false,
       [q, list] { return Unary(*q, &S::ListTiles, list); },
       [this, list_query] { return client_->ListTiles(list_query).status(); }},
      // The third tile (the first is read in the snapshot, the second on a leased connection).
      {"GetTiles", "GetTile", 2, true, [q, get] { return Streamed(*q, &S::GetTiles, get); },
       [this, three] { return client_->GetTiles(kMap, three, 0).status(); }},
      // The summary and two tiles have gone out.
      {"QueryRegion", "GetTile", 2, true,
       [q, region] { return Streamed(*q, &S::QueryRegion, region); },
       [this, region_query] { return client_->QueryRegion(region_query).status(); }},
  };
}

// The RPCs that compute a whole answer from several reads.
std::vector<Case> QueryFaultTest::AnswerCases() {
  v1::GetDiffRequest diff;  // every layer and LOD from the empty map: 40 listings
  diff.set_map_id(kMap);
  client::DiffQuery diff_query;
  diff_query.map_id = kMap;
  v1::GetDiffRequest objects_diff = diff;
  objects_diff.add_layers("objects");
  client::DiffQuery objects_diff_query = diff_query;
  objects_diff_query.layers = {core::Layer::kObjects};
  v1::ListObjectsRequest objects;
  objects.set_map_id(kMap);
  v1::GetTrajectoryRequest trajectory;
  trajectory.set_map_id(kMap);
  client::TrajectoryQuery trajectory_query;
  trajectory_query.map_id = kMap;
  client::GridQuery grid_query;  // 160 × 120 cells over the room, the walls and the furniture
  grid_query.map_id = kMap;
  grid_query.bbox = {Eigen::Vector3d(0.0, 0.0, 0.0), Eigen::Vector3d(8.0, 6.0, 0.0)};
  grid_query.min_z = 0.3;
  grid_query.max_z = 1.5;
  grid_query.max_range_m = 4.0;
  v1::GetOccupancyGridRequest grid;
  EXPECT_TRUE(google::protobuf::TextFormat::ParseFromString(
      "map_id: 'lab' bbox { min {} max { x: 8 y: 6 } } resolution_m: 0.05 min_z: 0.3 max_z: 1.5 "
      "max_range_m: 4",
      &grid));
  v1::GetModelRequest model;
  model.set_map_id(kMap);
  model.set_model_id(kModel);
  v1::Query::Stub* q = raw_.get();
  using S = v1::Query::Stub;
  return {
      // A listing of LOD 0 at the answered version, after those of the empty map.
      {"GetDiff", "Snapshot.ListTiles", 7, false,
       [q, diff] { return Unary(*q, &S::GetDiff, diff); },
       [this, diff_query] { return client_->GetDiff(diff_query).status(); }},
      // The objects tile's payload, after both listings; paged: no page goes out.
      {"GetDiffStream (objects)", "GetTile", 1, false,
       [q, objects_diff] { return Streamed(*q, &S::GetDiffStream, objects_diff); },
       [this, objects_diff_query] { return client_->GetDiff(objects_diff_query).status(); }},
      {"ListObjects", "GetTile", 1, false,
       [q, objects] { return Unary(*q, &S::ListObjects, objects); },
       [q, objects] {
         return FromGrpcStatus(Streamed(*q, &S::ListObjectsStream, objects).status);
       }},
      // The scans, after the registration results.
      {"GetTrajectory", "ListScans", 1, false,
       [q, trajectory] { return Unary(*q, &S::GetTrajectory, trajectory); },
       [this, trajectory_query] { return client_->GetTrajectory(trajectory_query).status(); }},
      // The second points tile's payload.
      {"GetOccupancyGrid", "GetTile", 2, false,
       [q, grid] { return Unary(*q, &S::GetOccupancyGrid, grid); },
       [this, grid_query] { return client_->GetOccupancyGrid(grid_query).status(); }},
      // The sensor positions, after every points tile.
      {"GetOccupancyGrid (poses)", "GetRegistrations", 1, false,
       [q, grid] { return Unary(*q, &S::GetOccupancyGrid, grid); },
       [this, grid_query] { return client_->GetOccupancyGrid(grid_query).status(); }},
      {"GetModel", "GetModel", 1, false, [q, model] { return Unary(*q, &S::GetModel, model); },
       [this] { return client_->GetModel(kMap, kModel).status(); }},
  };
}

TEST_F(QueryFaultTest, AStoreUnavailableMidAnswerFailsTheWholeCallUntilItAnswersAgain) {
  for (const std::vector<Case>& cases : {TileCases(), AnswerCases()}) {
    for (const Case& c : cases) ExpectFaultPassedOn(c, absl::StatusCode::kUnavailable);
  }
}

TEST_F(QueryFaultTest, DataLossAndInternalFromTheStoreArePassedOnWithTheirCode) {
  for (const absl::StatusCode code : {absl::StatusCode::kDataLoss, absl::StatusCode::kInternal}) {
    for (const std::vector<Case>& cases : {TileCases(), AnswerCases()}) {
      for (const Case& c : cases) ExpectFaultPassedOn(c, code);
    }
  }
}

// A watcher whose store fails ends with the store's code and sends no event of the version it
// could not read; watching again from the same version then delivers that event.
TEST_F(QueryFaultTest, AWatchWhoseStoreFailsEndsWithItsCodeAndResumesWhereItStopped) {
  absl::StatusOr<core::Version> before = writer_->LatestVersion(kMap);
  ASSERT_TRUE(before.ok()) << before.status();
  absl::StatusOr<core::Version> moved =
      writer_->CommitVersion(ObjectsCommit({Chair("chair-1", 2.6, 2.5)}));
  ASSERT_TRUE(moved.ok()) << moved.status();
  query_->watch_hub().Notify(kMap, *moved);
  client::WatchQuery watch;
  watch.map_id = kMap;
  watch.from_version = *before;
  watch.duration = std::chrono::seconds(20);  // a bound, should the watch not end
  std::vector<client::MapEvent> events;
  const auto first_event = [&events](const client::MapEvent& event) {
    events.push_back(event);
    return false;  // one is enough
  };
  for (const char* method : {"ListVersionsAfter", "ListChangedTiles", "GetVersionRange"}) {
    SCOPED_TRACE(method);
    const absl::Status fault = StoreFault(absl::StatusCode::kUnavailable, method);
    plan_->FailFrom(method, 1, fault);
    const absl::Status ended = client_->WatchMap(watch, first_event);
    EXPECT_EQ(plan_->failures(method), 1);
    EXPECT_EQ(ended.code(), absl::StatusCode::kUnavailable) << ended;
    EXPECT_THAT(std::string(ended.message()), HasSubstr(fault.message()));
    EXPECT_TRUE(events.empty());
    plan_->Clear();
  }
  const absl::Status resumed = client_->WatchMap(watch, first_event);
  EXPECT_TRUE(resumed.ok()) << resumed;
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].version, *moved);
  EXPECT_EQ(events[0].changed, std::vector<core::TileKey>{kObjectsKey});
}

// Localize builds the map's search grid from every points tile: a read failing half-way fails the
// call and leaves no grid behind, so the next call builds it whole and answers as the one after.
TEST_F(QueryFaultTest, ALocalizeWhoseGridReadFailsKeepsNoGridAndTheNextCallBuildsIt) {
  absl::StatusOr<client::Scan> scan = LabStops().Get(1);
  ASSERT_TRUE(scan.ok());
  absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(scan->cloud, {});
  ASSERT_TRUE(encoded.ok()) << encoded.status();
  client::LocalizeQuery query;
  query.map_id = kMap;
  query.extrinsic = scan->extrinsic;
  query.scan = *encoded;
  const absl::Status fault = StoreFault(absl::StatusCode::kDataLoss, "GetTile");
  plan_->FailFrom("GetTile", 3, fault);
  const absl::Status failed = client_->Localize(query).status();
  EXPECT_EQ(plan_->failures("GetTile"), 1);
  EXPECT_EQ(failed.code(), absl::StatusCode::kDataLoss) << failed;
  EXPECT_THAT(std::string(failed.message()), HasSubstr(fault.message()));
  plan_->Clear();

  absl::StatusOr<client::LocalizeResult> built = client_->Localize(query);
  ASSERT_TRUE(built.ok()) << built.status();
  EXPECT_TRUE(built->grid_built) << "a grid of the failed call was kept";
  absl::StatusOr<client::LocalizeResult> cached = client_->Localize(query);
  ASSERT_TRUE(cached.ok()) << cached.status();
  EXPECT_FALSE(cached->grid_built);
  EXPECT_EQ(cached->pose.translation, built->pose.translation);
  EXPECT_EQ(cached->score, built->score);
  EXPECT_LT((built->pose.translation - StopPose(1).translation).norm(), 0.1);
}

}  // namespace
}  // namespace hybridmap::service
