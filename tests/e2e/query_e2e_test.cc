// End to end through the real hybridmapd: a watcher is woken by the commit itself (not by the
// store poll), GetDiff lists the objects added, changed and removed between two versions, and
// GetModel serves a built-in model of the library (mesh and VRML as in models/), and the query
// lane options reach the daemon; GetTiles streams cancelled or expired in the lane's queue or
// mid-stream leave the daemon answering exactly.
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/client.h"
#include "client/scan_uploader.h"
#include "core/content_hash.h"
#include "core/file_io.h"
#include "core/hybrid_codec.h"
#include "core/hybrid_map.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "proto/wire.h"
#include "storage/map_store.h"
#include "storage/testing/many_tiles.h"
#include "tests/testing/server_process.h"
#include "tests/testing/test_store.h"

namespace hybridmap {
namespace {

using testing::ServerProcess;
using testing::TempDir;

// A 12 m x 8 m room with two boxes, sampled with a fixed seed (map frame).
std::vector<Eigen::Vector3f> Room() {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::vector<Eigen::Vector3f> pts;
  for (int i = 0; i < 40000; ++i) {
    const float a = u(rng), b = u(rng);
    switch (i % 6) {
      case 0:
        pts.emplace_back(12 * a, 8 * b, 0.0f);
        break;
      case 1:
        pts.emplace_back(12 * a, 0.0f, 2.5f * b);
        break;
      case 2:
        pts.emplace_back(0.0f, 8 * a, 2.5f * b);
        break;
      case 3:
        pts.emplace_back(12.0f, 8 * a, 2.5f * b);
        break;
      case 4:
        pts.emplace_back(3.0f + a, 5.0f, 1.2f * b);
        break;
      default:
        pts.emplace_back(8.0f, 2.0f + a, 0.8f * b);
        break;
    }
  }
  return pts;
}

// Scan `index` of a robot driving along y = 4 (sensor frame = base frame, points within 6 m).
class RoomScans : public client::ScanSource {
 public:
  RoomScans(const std::vector<Eigen::Vector3f>* room, size_t first, size_t count)
      : room_(room), first_(first), count_(count) {}
  size_t size() const override { return first_ + count_; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    client::Scan scan;
    scan.stamp_ns = 1'000'000'000LL * (static_cast<int64_t>(index) + 1);
    scan.odom_pose.translation = {3.0 + 1.0 * static_cast<double>(index), 4.0, 0.3};
    const Eigen::Vector3f at = scan.odom_pose.translation.cast<float>();
    for (const Eigen::Vector3f& p : *room_) {
      if ((p - at).norm() < 6.0f) scan.cloud.points.push_back(p - at);
    }
    return scan;
  }

 private:
  const std::vector<Eigen::Vector3f>* room_;
  size_t first_, count_;
};

class QueryE2ETest : public ::testing::Test {
 protected:
  void StartServer(const std::vector<std::string>& extra) {
    server_ = std::make_unique<ServerProcess>(HYBRIDMAPD_PATH, dir_.File("q.sqlite"), dir_.path());
    ASSERT_TRUE(server_->Start(0, extra));
    client_ = std::make_unique<client::Client>(client::CreateChannel(server_->address()));
    query_ = v1::Query::NewStub(client_->channel());
  }
  void TearDown() override {
    client_.reset();
    if (server_ != nullptr && server_->running()) {
      EXPECT_EQ(server_->Terminate(), 0);
    }
  }

  TempDir dir_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<client::Client> client_;
  std::unique_ptr<v1::Query::Stub> query_;
};

// The store poll is set to 10 minutes: an event that arrives within the watch's 60 s can only
// have been woken by the map worker's commit notification.
TEST_F(QueryE2ETest, AWatcherIsWokenByTheCommitItself) {
  StartServer({"--hybrid-pass", "off", "--watch-poll-ms", "600000"});
  ASSERT_TRUE(client_->CreateMap("live", "").ok());
  const std::vector<Eigen::Vector3f> room = Room();

  std::mutex mu;
  std::vector<client::MapEvent> events;
  absl::Status watch_status;
  std::thread watcher([&] {
    client::Client own(client::CreateChannel(server_->address()));
    client::WatchQuery query;
    query.map_id = "live";
    query.from_version = 0;
    query.duration = std::chrono::seconds(60);
    const absl::Status s = own.WatchMap(query, [&](const client::MapEvent& event) {
      std::lock_guard<std::mutex> lock(mu);
      events.push_back(event);
      return events.size() < 2;
    });
    std::lock_guard<std::mutex> lock(mu);
    watch_status = s;
  });
  const auto upload = [&](size_t index) {
    client::ScanUploader uploader(*client_, {"live", "bot", "bot.run"}, client::UploadOptions{});
    RoomScans source(&room, index, 1);
    client::UploadResult result = uploader.Run(source);
    EXPECT_TRUE(result.status.ok()) << result.status;
    EXPECT_EQ(result.registrations.size(), 1u);
    return result.registrations.empty() ? client::RegistrationResult{}
                                        : result.registrations.front();
  };
  // No ASSERT before the watcher is joined (it ends by itself after `duration`).
  const client::RegistrationResult first = upload(0);
  EXPECT_EQ(first.state, client::ScanState::kRegistered) << first.reason;
  // Wait until the watcher has sent version 1: from then on it is subscribed and waiting, so the
  // next version reaches it only through a wake-up.
  bool first_seen = false;
  for (int i = 0; i < 300 && !first_seen; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    std::lock_guard<std::mutex> lock(mu);
    first_seen = !events.empty();
  }
  EXPECT_TRUE(first_seen) << "no event for version " << first.version << " within 15 s";
  client::RegistrationResult second;
  if (first_seen) {
    second = upload(1);
    EXPECT_EQ(second.state, client::ScanState::kRegistered) << second.reason;
  }
  watcher.join();
  ASSERT_TRUE(first_seen);
  EXPECT_EQ(events[0].version, first.version);
  ASSERT_TRUE(watch_status.ok()) << watch_status;
  ASSERT_EQ(events.size(), 2u) << "the second commit did not wake the watcher within 60 s";
  const client::MapEvent& event = events[1];
  EXPECT_EQ(event.map_id, "live");
  EXPECT_EQ(event.version, second.version);
  EXPECT_EQ(event.cause, "scan " + std::to_string(second.scan_id) + " registered");
  // The changed keys are exactly the tiles that version wrote (GetDiff of that one version).
  client::DiffQuery diff;
  diff.map_id = "live";
  diff.from_version = second.version - 1;
  diff.to_version = second.version;
  absl::StatusOr<client::MapDiff> changes = client_->GetDiff(diff);
  ASSERT_TRUE(changes.ok()) << changes.status();
  std::vector<core::TileKey> expected;
  for (const client::TileChange& c : changes->tiles) expected.push_back(c.key);
  std::vector<core::TileKey> got = event.changed;
  std::sort(expected.begin(), expected.end());
  std::sort(got.begin(), got.end());
  EXPECT_FALSE(got.empty());
  EXPECT_EQ(got, expected);
}

core::ObjectInstance Object(const std::string& id, const std::string& model, double x, double y,
                            double yaw = 0.0) {
  core::ObjectInstance o;
  o.id = id;
  o.model_id = model;
  o.class_name = model;
  o.pose.translation = {x, y, 0.0};
  o.pose.rotation = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  o.size = {0.5, 0.5, 0.9};
  o.confidence = 0.75;
  o.bbox_min = {x - 0.25, y - 0.25, 0.0};
  o.bbox_max = {x + 0.25, y + 0.25, 0.9};
  o.cluster_id = 3;
  o.fitness_rmse_m = 0.01;
  return o;
}

// Commits one version of map "objs" straight into the database beside the running server (the
// map has no scans, so no worker writes it): `put` maps ix to the objects of tile (ix, 0, 0),
// encoded with the hybrid codec as the pass writes them; other tiles stay as they were.
core::Version CommitObjects(storage::MapStore& store,
                            const std::map<int, std::vector<core::ObjectInstance>>& put) {
  storage::VersionCommit commit;
  commit.map_name = "objs";
  commit.cause = "objects";
  for (const auto& [ix, objects] : put) {
    absl::StatusOr<std::string> payload = core::EncodeObjectsPayload(objects);
    EXPECT_TRUE(payload.ok()) << payload.status();
    storage::TileWrite tile;
    tile.key.layer = core::Layer::kObjects;
    tile.key.ix = ix;
    tile.parts.push_back({core::kHybridCodecName, core::kHybridCodecVersion,
                          static_cast<uint32_t>(objects.size()), payload.value_or("")});
    commit.put_tiles.push_back(std::move(tile));
  }
  absl::StatusOr<core::Version> v = store.CommitVersion(commit);
  EXPECT_TRUE(v.ok()) << v.status();
  return v.ok() ? *v : 0;
}

TEST_F(QueryE2ETest, DiffListsObjectsAddedChangedAndRemoved) {
  StartServer({"--hybrid-pass", "off"});
  client::MapSettings settings;
  settings.tile_edge_m = 4.0;
  ASSERT_TRUE(client_->CreateMap("objs", "", settings).ok());
  auto store = testing::OpenTestStore(dir_.File("q.sqlite"));
  ASSERT_TRUE(store.ok()) << store.status();
  // Version 1: a and b in tile (0, 0), c in tile (1, 0), d in tile (2, 0).
  const core::Version v1 =
      CommitObjects(**store, {{0, {Object("a", "chair", 1, 1), Object("b", "table", 2, 2)}},
                              {1, {Object("c", "chair", 5, 1)}},
                              {2, {Object("d", "desk", 9, 1)}}});
  // Version 2: a moves to tile (2, 0) and turns, b is gone, e is new in tile (0, 0); c and d
  // stay as they were (d shares its tile with a's new place, c's tile is untouched).
  const core::Version v2 =
      CommitObjects(**store, {{0, {Object("e", "stool", 3, 3)}},
                              {2, {Object("d", "desk", 9, 1), Object("a", "chair", 10, 2, 0.5)}}});
  ASSERT_EQ(v2, v1 + 1);

  const auto diff = [&](int64_t from, int64_t to, const v1::BoundingBox* box,
                        std::vector<std::string> layers, v1::MapDiff* out) {
    v1::GetDiffRequest request;
    request.set_map_id("objs");
    request.set_from_version(from);
    request.set_to_version(to);
    for (const std::string& layer : layers) request.add_layers(layer);
    if (box != nullptr) *request.mutable_bbox() = *box;
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    return query_->GetDiff(&context, request, out);
  };
  v1::MapDiff answer;
  grpc::Status s = diff(v1, v2, nullptr, {}, &answer);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(answer.from_version(), v1);
  EXPECT_EQ(answer.to_version(), v2);
  ASSERT_EQ(answer.objects_size(), 3);
  const v1::ObjectChange& a = answer.objects(0);
  EXPECT_EQ(a.object_id(), "a");
  EXPECT_EQ(a.kind(), v1::CHANGE_KIND_CHANGED);
  EXPECT_EQ(a.from().pose().translation().x(), 1.0);
  EXPECT_EQ(a.to().pose().translation().x(), 10.0);
  EXPECT_EQ(a.to().pose().translation().y(), 2.0);
  EXPECT_NEAR(a.to().pose().rotation().z(), std::sin(0.25), 1e-12);
  EXPECT_NEAR(a.to().pose().rotation().w(), std::cos(0.25), 1e-12);
  EXPECT_EQ(a.to().class_name(), "chair");
  EXPECT_EQ(a.to().model_id(), "chair");
  EXPECT_EQ(a.to().score(), 0.75);
  EXPECT_EQ(a.to().bbox().max().x(), 10.25);
  const v1::ObjectChange& b = answer.objects(1);
  EXPECT_EQ(b.object_id(), "b");
  EXPECT_EQ(b.kind(), v1::CHANGE_KIND_REMOVED);
  EXPECT_EQ(b.from().model_id(), "table");
  EXPECT_EQ(b.from().pose().translation().x(), 2.0);
  EXPECT_FALSE(b.has_to());
  const v1::ObjectChange& e = answer.objects(2);
  EXPECT_EQ(e.object_id(), "e");
  EXPECT_EQ(e.kind(), v1::CHANGE_KIND_ADDED);
  EXPECT_FALSE(e.has_from());
  EXPECT_EQ(e.to().model_id(), "stool");
  EXPECT_EQ(e.to().pose().translation().y(), 3.0);
  // The tiles: (0, 0) changed, (2, 0) changed; (1, 0) untouched.
  ASSERT_EQ(answer.tiles_size(), 2);
  EXPECT_EQ(answer.tiles(0).key().ix(), 0);
  EXPECT_EQ(answer.tiles(0).kind(), v1::CHANGE_KIND_CHANGED);
  EXPECT_EQ(answer.tiles(1).key().ix(), 2);
  EXPECT_EQ(answer.tiles(1).kind(), v1::CHANGE_KIND_CHANGED);

  // From the empty map: every object of version 2 is added.
  answer.Clear();
  s = diff(0, v2, nullptr, {"objects"}, &answer);
  ASSERT_TRUE(s.ok()) << s.error_message();
  std::vector<std::string> ids;
  for (const v1::ObjectChange& c : answer.objects()) {
    EXPECT_EQ(c.kind(), v1::CHANGE_KIND_ADDED) << c.object_id();
    ids.push_back(c.object_id());
  }
  EXPECT_EQ(ids, (std::vector<std::string>{"a", "c", "d", "e"}));
  // A box around a's new place: a moved INTO it, so it is CHANGED (with its old pose), not added.
  v1::BoundingBox box;
  box.mutable_min()->set_x(8.5);
  box.mutable_min()->set_y(1.5);
  box.mutable_min()->set_z(-1);
  box.mutable_max()->set_x(11);
  box.mutable_max()->set_y(3);
  box.mutable_max()->set_z(1);
  answer.Clear();
  s = diff(v1, v2, &box, {}, &answer);
  ASSERT_TRUE(s.ok()) << s.error_message();
  ASSERT_EQ(answer.objects_size(), 1);
  EXPECT_EQ(answer.objects(0).object_id(), "a");
  EXPECT_EQ(answer.objects(0).kind(), v1::CHANGE_KIND_CHANGED);
  EXPECT_EQ(answer.objects(0).from().pose().translation().x(), 1.0);
  // Without the objects layer (or LOD 0) no object is listed; the same version twice: nothing.
  answer.Clear();
  s = diff(v1, v2, nullptr, {"points", "structure"}, &answer);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(answer.objects_size(), 0);
  answer.Clear();
  s = diff(v2, v2, nullptr, {}, &answer);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(answer.objects_size() + answer.tiles_size(), 0);

  // The streamed forms answer the same (one page each here: the answers are small).
  v1::GetDiffRequest diff_request;
  diff_request.set_map_id("objs");
  diff_request.set_from_version(v1);
  diff_request.set_to_version(v2);
  v1::ListObjectsRequest objects_request;
  objects_request.set_map_id("objs");
  const auto read_all = [](auto reader, auto* whole) {
    std::decay_t<decltype(*whole)> page;
    size_t pages = 0;
    while (reader->Read(&page)) {
      whole->MergeFrom(page);
      ++pages;
    }
    EXPECT_TRUE(reader->Finish().ok());
    return pages;
  };
  for (int form = 0; form < 2; ++form) {
    grpc::ClientContext unary_context, stream_context;
    v1::MapDiff unary_diff, streamed_diff;
    v1::ListObjectsResponse unary_objects, streamed_objects;
    if (form == 0) {
      ASSERT_TRUE(query_->GetDiff(&unary_context, diff_request, &unary_diff).ok());
      EXPECT_EQ(read_all(query_->GetDiffStream(&stream_context, diff_request), &streamed_diff), 1u);
      EXPECT_EQ(streamed_diff.SerializeAsString(), unary_diff.SerializeAsString());
    } else {
      ASSERT_TRUE(query_->ListObjects(&unary_context, objects_request, &unary_objects).ok());
      EXPECT_EQ(unary_objects.objects_size(), 4);  // a, c, d, e at the latest version
      EXPECT_EQ(
          read_all(query_->ListObjectsStream(&stream_context, objects_request), &streamed_objects),
          1u);
      EXPECT_EQ(streamed_objects.SerializeAsString(), unary_objects.SerializeAsString());
    }
  }
}

// PLY header counts, the VRML's point and face counts, both against library.json.
TEST_F(QueryE2ETest, GetModelServesABuiltInModelsMeshAndVrml) {
  const std::string models = HYBRIDMAP_SOURCE_DIR "/models";
  StartServer({"--hybrid-pass", "off", "--models", models});
  ASSERT_TRUE(client_->CreateMap("m", "").ok());
  std::ifstream lib(models + "/library.json");
  const nlohmann::json library = nlohmann::json::parse(lib);
  int checked = 0;
  for (const nlohmann::json& entry : library["models"]) {
    if (!entry.value("in_library", false)) continue;
    const std::string id = entry["id"];
    if (id != "chair" && id != "whiteboard") continue;  // two models are enough
    v1::GetModelRequest request;
    request.set_map_id("m");
    request.set_model_id(id);
    v1::Model model;
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    const grpc::Status s = query_->GetModel(&context, request, &model);
    ASSERT_TRUE(s.ok()) << id << ": " << s.error_message();
    EXPECT_EQ(model.model_id(), id);
    EXPECT_EQ(model.class_name(), entry["class"].get<std::string>());
    EXPECT_FALSE(model.uploaded());
    EXPECT_EQ(model.mesh_format(), "ply");
    // Byte for byte the library's files.
    EXPECT_EQ(model.mesh(),
              core::ReadFile(models + "/" + entry["mesh"].get<std::string>()).value_or("?"));
    EXPECT_EQ(model.vrml(),
              core::ReadFile(models + "/" + entry["vrml"].get<std::string>()).value_or("?"));
    const std::vector<double> size = entry["size_m"];
    EXPECT_NEAR(model.size().x(), size[0], 1e-6);
    EXPECT_NEAR(model.size().y(), size[1], 1e-6);
    EXPECT_NEAR(model.size().z(), size[2], 1e-6);
    const int vertices = entry["vertices"], triangles = entry["triangles"];
    // PLY: the header's counts, and a binary body of exactly that many vertices and triangles.
    const std::string& ply = model.mesh();
    const size_t header_end = ply.find("end_header\n");
    ASSERT_NE(header_end, std::string::npos) << id;
    const std::string header = ply.substr(0, header_end);
    EXPECT_EQ(header.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u) << id;
    EXPECT_NE(header.find("element vertex " + std::to_string(vertices) + "\n"), std::string::npos);
    EXPECT_NE(header.find("element face " + std::to_string(triangles) + "\n"), std::string::npos);
    const size_t body = ply.size() - header_end - std::string("end_header\n").size();
    EXPECT_EQ(body, static_cast<size_t>(vertices) * 12 + static_cast<size_t>(triangles) * 13) << id;
    // VRML 97: one IndexedFaceSet whose point list has `vertices` triples and whose coordIndex
    // has `triangles` faces, each ended by -1.
    const std::string& vrml = model.vrml();
    EXPECT_EQ(vrml.rfind("#VRML V2.0 utf8\n", 0), 0u) << id;
    const size_t points_at = vrml.find("point [");
    const size_t points_end = vrml.find(']', points_at);
    const size_t index_at = vrml.find("coordIndex [");
    const size_t index_end = vrml.find(']', index_at);
    ASSERT_TRUE(points_at != std::string::npos && index_at != std::string::npos) << id;
    std::istringstream points(vrml.substr(points_at + 7, points_end - points_at - 7));
    std::string token;
    int numbers = 0;
    while (points >> token) {
      if (!token.empty() && token.back() == ',') token.pop_back();
      if (token.empty()) continue;
      std::stod(token);
      ++numbers;
    }
    EXPECT_EQ(numbers, 3 * vertices) << id;
    std::istringstream indices(vrml.substr(index_at + 12, index_end - index_at - 12));
    int faces = 0, in_face = 0;
    while (indices >> token) {
      if (!token.empty() && token.back() == ',') token.pop_back();
      if (token.empty()) continue;
      const int index = std::stoi(token);
      if (index == -1) {
        EXPECT_EQ(in_face, 3) << id << " face " << faces;
        ++faces;
        in_face = 0;
        continue;
      }
      EXPECT_GE(index, 0);
      EXPECT_LT(index, vertices);
      ++in_face;
    }
    EXPECT_EQ(faces, triangles) << id;
    ++checked;
  }
  EXPECT_EQ(checked, 2);
  // A built-in id on an unknown map is NOT_FOUND naming the map.
  v1::GetModelRequest request;
  request.set_map_id("nosuchmap");
  request.set_model_id("chair");
  v1::Model model;
  grpc::ClientContext context;
  const grpc::Status s = query_->GetModel(&context, request, &model);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(s.error_message().find("nosuchmap"), std::string::npos) << s.error_message();
}

// Commits, straight into the database at `db`, one version of map `map` with tile ix = i of random
// parts of sizes[i] bytes ("raw" codec, 100 points each); returns the parts' payloads.
absl::StatusOr<std::vector<std::vector<std::string>>> CommitRandomTiles(
    const std::string& db, const std::string& map, const std::vector<std::vector<size_t>>& sizes,
    uint32_t seed) {
  auto store = testing::OpenTestStore(db);
  if (!store.ok()) return store.status();
  storage::VersionCommit commit;
  commit.map_name = map;
  commit.cause = "tiles";
  std::mt19937 rng(seed);
  std::vector<std::vector<std::string>> payloads;
  for (size_t i = 0; i < sizes.size(); ++i) {
    storage::TileWrite tile;
    tile.key.ix = static_cast<int32_t>(i);
    payloads.emplace_back();
    for (const size_t size : sizes[i]) {
      std::string payload(size, '\0');
      for (char& c : payload) c = static_cast<char>(rng());
      payloads.back().push_back(payload);
      tile.parts.push_back({"raw", "1", 100, payload});
    }
    commit.put_tiles.push_back(std::move(tile));
  }
  absl::StatusOr<core::Version> committed = (*store)->CommitVersion(commit);
  if (!committed.ok()) return committed.status();
  return payloads;
}

// Field 19 (nice) of a /proc/<pid>/stat or /proc/<pid>/task/<tid>/stat file.
// GetTiles runs on the callback API, one lane step per message. With one lane thread, many
// concurrent calls that expire while queued or mid-stream, or are cancelled after their first
// message, end with DEADLINE_EXCEEDED / CANCELLED (or OK when fast enough), and afterwards the
// daemon still answers a full GetTiles exactly (every tile's bytes hash to its content hash).
TEST_F(QueryE2ETest, TileStreamsCancelledInTheLaneLeaveTheDaemonAnsweringExactly) {
  StartServer({"--hybrid-pass", "off", "--query-threads", "1", "--query-inline-when-idle", "off"});
  ASSERT_TRUE(client_->CreateMap("big", "").ok());
  constexpr int kTiles = 8;
  std::vector<std::vector<size_t>> sizes;
  for (int i = 0; i < kTiles; ++i) sizes.push_back({200'000 + 1000 * static_cast<size_t>(i)});
  ASSERT_TRUE(CommitRandomTiles(dir_.File("q.sqlite"), "big", sizes, 5).ok());

  v1::GetTilesRequest request;
  request.set_map_id("big");
  for (int i = 0; i < kTiles; ++i) {
    core::TileKey key;
    key.ix = i;
    wire::ToProto(key, request.add_keys());
  }
  std::mutex mu;
  std::map<grpc::StatusCode, int> codes;
  std::vector<std::thread> callers;
  for (int c = 0; c < 8; ++c) {
    callers.emplace_back([&, c] {
      for (int k = 0; k < 6; ++k) {
        grpc::ClientContext context;
        const bool cancel = (c + k) % 2 == 0;
        context.set_deadline(std::chrono::system_clock::now() +
                             std::chrono::milliseconds(cancel ? 5000 : 1 + k));
        auto reader = query_->GetTiles(&context, request);
        v1::TilePart part;
        if (cancel && reader->Read(&part)) context.TryCancel();
        while (reader->Read(&part)) {
        }
        const grpc::Status s = reader->Finish();
        std::lock_guard<std::mutex> lock(mu);
        ++codes[s.error_code()];
        if (cancel) {
          EXPECT_EQ(s.error_code(), grpc::StatusCode::CANCELLED) << s.error_message();
        } else {
          EXPECT_TRUE(s.ok() || s.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED)
              << s.error_code() << " " << s.error_message();
        }
      }
    });
  }
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(codes[grpc::StatusCode::CANCELLED], 24);
  EXPECT_GT(codes[grpc::StatusCode::DEADLINE_EXCEEDED], 0);

  v1::ListTilesRequest list;
  list.set_map_id("big");
  v1::ListTilesResponse listed;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(query_->ListTiles(&context, list, &listed).ok());
  }
  ASSERT_EQ(listed.tiles_size(), kTiles);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  auto reader = query_->GetTiles(&context, request);
  v1::TilePart part;
  int received = 0;
  while (reader->Read(&part)) {
    ASSERT_LT(received, kTiles);
    EXPECT_EQ(part.key().ix(), received);
    EXPECT_EQ(core::Fnv1a64(part.data()), listed.tiles(received).content_hash());
    EXPECT_EQ(part.data().size(), 200'000u + 1000u * static_cast<unsigned>(received));
    ++received;
  }
  const grpc::Status s = reader->Finish();
  EXPECT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(received, kTiles);
}

// One server-streaming call through the generic stub: the request's bytes in, each message's bytes
// out (exactly as they came off the wire).
grpc::Status RawStream(grpc::GenericStub& generic, const std::string& method,
                       const std::string& request, std::vector<std::string>* messages) {
  grpc::CompletionQueue cq;
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  auto call = generic.PrepareCall(&context, "/hybridmap.v1.Query/" + method, &cq);
  void* tag = nullptr;
  bool ok = false;
  call->StartCall(&cq);
  cq.Next(&tag, &ok);
  grpc::Slice slice(request);
  grpc::ByteBuffer buffer(&slice, 1);
  call->WriteLast(buffer, grpc::WriteOptions(), &cq);
  cq.Next(&tag, &ok);
  while (true) {
    grpc::ByteBuffer response;
    call->Read(&response, &cq);
    cq.Next(&tag, &ok);
    if (!ok) break;
    std::vector<grpc::Slice> slices;
    EXPECT_TRUE(response.Dump(&slices).ok());
    std::string bytes;
    for (const grpc::Slice& s : slices) {
      bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    }
    messages->push_back(std::move(bytes));
  }
  grpc::Status status;
  call->Finish(&status, &cq);
  cq.Next(&tag, &ok);
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
  return status;
}

// GetTile (a raw callback method like GetTiles, the payload sent by reference) answers exactly
// the bytes GetTiles answers for the same key, and they parse to the stored payload: payloads at
// the lengths where the length varint of `data` grows (127/128, 16383/16384 bytes), the largest
// part, a tile of three parts; cached (second read) and not.
TEST_F(QueryE2ETest, GetTileAnswersTheSameBytesAsGetTilesAtVarintBoundaries) {
  StartServer({"--hybrid-pass", "off"});
  ASSERT_TRUE(client_->CreateMap("sizes", "").ok());
  // Per tile, its parts' payload lengths; the largest part the store accepts is 1 MiB.
  const std::vector<std::vector<size_t>> sizes = {{1},     {127},     {128},          {16383},
                                                  {16384}, {1 << 20}, {16384, 128, 1}};
  const absl::StatusOr<std::vector<std::vector<std::string>>> payloads =
      CommitRandomTiles(dir_.File("q.sqlite"), "sizes", sizes, 11);
  ASSERT_TRUE(payloads.ok()) << payloads.status();

  grpc::GenericStub generic(client_->channel());
  for (int pass = 0; pass < 2; ++pass) {
    for (size_t i = 0; i < sizes.size(); ++i) {
      SCOPED_TRACE(absl::StrCat("pass ", pass, ", tile ", i, " of ", sizes[i].size(), " parts"));
      core::TileKey key;
      key.ix = static_cast<int32_t>(i);
      v1::GetTileRequest one;
      one.set_map_id("sizes");
      wire::ToProto(key, one.mutable_key());
      v1::GetTilesRequest many;
      many.set_map_id("sizes");
      wire::ToProto(key, many.add_keys());
      std::vector<std::string> from_one, from_many;
      ASSERT_TRUE(RawStream(generic, "GetTile", one.SerializeAsString(), &from_one).ok());
      ASSERT_TRUE(RawStream(generic, "GetTiles", many.SerializeAsString(), &from_many).ok());
      ASSERT_EQ(from_one.size(), sizes[i].size());
      EXPECT_EQ(from_one, from_many);
      std::string all;
      for (const std::string& p : (*payloads)[i]) all += p;
      for (size_t j = 0; j < from_one.size(); ++j) {
        v1::TilePart part;
        ASSERT_TRUE(part.ParseFromString(from_one[j]));
        EXPECT_EQ(part.data(), (*payloads)[i][j]);
        EXPECT_EQ(part.key().ix(), key.ix);
        EXPECT_EQ(part.version(), 1);
        EXPECT_EQ(part.part_index(), j);
        EXPECT_EQ(part.part_count(), sizes[i].size());
        EXPECT_EQ(part.encoding().codec(), "raw");
        EXPECT_EQ(part.encoding().point_count(), 100u);
        EXPECT_EQ(part.content_hash(), core::Fnv1a64(all));
        EXPECT_EQ(part.ByteSizeLong(), from_one[j].size());
      }
    }
  }
  // Its errors are those of GetTiles, naming `key`.
  v1::GetTileRequest missing;
  missing.set_map_id("sizes");
  std::vector<std::string> none;
  grpc::Status s = RawStream(generic, "GetTile", missing.SerializeAsString(), &none);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(s.error_message(), "key is missing");
  core::TileKey absent;
  absent.ix = 99;
  wire::ToProto(absent, missing.mutable_key());
  s = RawStream(generic, "GetTile", missing.SerializeAsString(), &none);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(s.error_message().find("does not exist at version 1"), std::string::npos)
      << s.error_message();
  EXPECT_TRUE(none.empty());
}

// GetTile, GetTiles and QueryRegion parse their requests themselves (raw methods): bytes that are
// not a request answer INVALID_ARGUMENT naming the message type, and the daemon goes on answering.
TEST_F(QueryE2ETest, RawTileMethodsRefuseRequestsThatDoNotParse) {
  StartServer({"--hybrid-pass", "off"});
  ASSERT_TRUE(client_->CreateMap("m", "").ok());
  grpc::GenericStub generic(client_->channel());
  // Field 1 (map_id) announced with 5 bytes, followed by 1: truncated.
  const std::string garbage("\x0a\x05m", 3);
  for (const std::string method : {"GetTile", "GetTiles", "QueryRegion"}) {
    SCOPED_TRACE(method);
    grpc::CompletionQueue cq;
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    auto call = generic.PrepareCall(&context, "/hybridmap.v1.Query/" + method, &cq);
    void* tag = nullptr;
    bool ok = false;
    auto step = [&](int expected) {
      ASSERT_TRUE(cq.Next(&tag, &ok));
      ASSERT_EQ(tag, reinterpret_cast<void*>(static_cast<intptr_t>(expected)));
    };
    call->StartCall(reinterpret_cast<void*>(1));
    step(1);
    ASSERT_TRUE(ok);
    grpc::Slice slice(garbage);
    grpc::ByteBuffer request(&slice, 1);
    call->WriteLast(request, grpc::WriteOptions(), reinterpret_cast<void*>(2));
    step(2);
    grpc::ByteBuffer response;
    call->Read(&response, reinterpret_cast<void*>(3));
    step(3);
    EXPECT_FALSE(ok);  // no message: the call ends with its status
    grpc::Status status;
    call->Finish(&status, reinterpret_cast<void*>(4));
    step(4);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << status.error_message();
    const std::string type = "hybridmap.v1." + method + "Request";
    EXPECT_NE(status.error_message().find(type), std::string::npos) << status.error_message();
    cq.Shutdown();
    while (cq.Next(&tag, &ok)) {
    }
  }
  // Still answering, with the right codes.
  v1::QueryRegionRequest region;
  region.set_map_id("m");
  grpc::ClientContext context;
  auto reader = query_->QueryRegion(&context, region);
  v1::RegionMessage message;
  ASSERT_TRUE(reader->Read(&message));
  ASSERT_TRUE(message.has_summary());
  EXPECT_EQ(message.summary().send_size(), 0);
  EXPECT_FALSE(reader->Read(&message));
  EXPECT_TRUE(reader->Finish().ok());
  v1::GetTilesRequest tiles;
  tiles.set_map_id("m");
  wire::ToProto(core::TileKey{}, tiles.add_keys());
  grpc::ClientContext context2;
  auto tile_reader = query_->GetTiles(&context2, tiles);
  v1::TilePart part;
  EXPECT_FALSE(tile_reader->Read(&part));
  EXPECT_EQ(tile_reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
}

int StatNice(const std::string& path) {
  std::ifstream in(path);
  std::string stat;
  std::getline(in, stat);
  std::istringstream fields(stat.substr(stat.rfind(')') + 2));
  std::string field;
  for (int i = 3; i <= 19 && fields >> field; ++i) {
  }
  return std::stoi(field);
}

// The nice values of the threads of `pid` named `name`.
std::vector<int> ThreadNices(pid_t pid, const std::string& name) {
  std::vector<int> nices;
  const std::string dir = "/proc/" + std::to_string(pid) + "/task";
  std::error_code ec;
  for (const auto& task : std::filesystem::directory_iterator(dir, ec)) {
    std::ifstream comm(task.path() / "comm");
    std::string thread_name;
    std::getline(comm, thread_name);
    if (thread_name == name) nices.push_back(StatNice(task.path() / "stat"));
  }
  return nices;
}

// The query lane options reach the daemon: queries are answered through exactly --query-threads
// lane threads, each --query-nice-increment below the daemon's main thread; 0 threads: none; an
// out-of-range value (of these or of --malloc-trim-threshold-mb) is a usage error (exit 2).
TEST(QueryLaneE2ETest, DaemonAnswersQueriesOnItsLaneThreadsAtTheConfiguredPriority) {
  TempDir dir;
  for (const auto& [threads, increment] : std::vector<std::pair<int, int>>{{3, 7}, {0, 10}}) {
    ServerProcess server(HYBRIDMAPD_PATH, dir.File("lane.sqlite"), dir.path());
    ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off", "--query-threads", std::to_string(threads),
                                 "--query-nice-increment", std::to_string(increment)}));
    auto stub = v1::Query::NewStub(
        grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    v1::ListTilesRequest request;
    request.set_map_id("nosuchmap");
    v1::ListTilesResponse response;
    const grpc::Status s = stub->ListTiles(&context, request, &response);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND) << s.error_message();

    const int daemon_nice = StatNice("/proc/" + std::to_string(server.pid()) + "/stat");
    std::vector<int> lane;
    for (int i = 0; i < 100; ++i) {  // every lane thread lowers itself as it starts
      lane = ThreadNices(server.pid(), "hm-query-lane");
      if (std::count(lane.begin(), lane.end(), daemon_nice + increment) == threads) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    EXPECT_EQ(lane, std::vector<int>(static_cast<size_t>(threads), daemon_nice + increment))
        << "threads " << threads;
    EXPECT_EQ(server.Terminate(), 0);
  }
  std::string out;
  for (const auto& [flag, value] :
       std::vector<std::pair<std::string, std::string>>{{"--query-threads", "65"},
                                                        {"--malloc-trim-threshold-mb", "1025"},
                                                        {"--query-share-while-writing", "0"}}) {
    EXPECT_EQ(
        testing::RunCommand({HYBRIDMAPD_PATH, "--db", dir.File("usage.sqlite"), flag, value}, &out),
        2)
        << flag << " " << value << ": " << out;
  }
  // Refused by CLI11's on|off check (its own exit code, as for --hybrid-pass).
  EXPECT_NE(testing::RunCommand({HYBRIDMAPD_PATH, "--db", dir.File("usage.sqlite"),
                                 "--query-inline-when-idle", "maybe"},
                                &out),
            0)
      << out;
}

// Answers above the 4 MiB message limit through the real daemon (its send limit is 4 MiB) and the
// CLI: 100 000 tiles (~6.3 MB listed) written straight into the database. `hybridmap tiles --json`
// lists them all, equal to the store's listing (keys and content hashes), `hybridmap diff` counts
// them all; the unary ListTiles answers RESOURCE_EXHAUSTED naming ListTilesStream, not the
// transport's "Sent message larger than max".
TEST_F(QueryE2ETest, TheCliGetsAnswersAboveFourMebibytesWhole) {
  StartServer({"--hybrid-pass", "off"});
  ASSERT_TRUE(client_->CreateMap("big", "").ok());
  auto store = testing::OpenTestStore(dir_.File("q.sqlite"));
  ASSERT_TRUE(store.ok()) << store.status();
  auto version = (*store)->CommitVersion(storage::testing::ManyTilesCommit("big", 100'000));
  ASSERT_TRUE(version.ok()) << version.status();
  auto stored = (*store)->ListTiles("big", core::Layer::kPoints, 0, *version, std::nullopt);
  ASSERT_TRUE(stored.ok()) << stored.status();
  ASSERT_EQ(stored->size(), 100'000u);

  std::string out;
  ASSERT_EQ(
      testing::RunCommand(
          {HYBRIDMAP_CLI_PATH, "tiles", "big", "--server", server_->address(), "--json"}, &out),
      0)
      << out.substr(0, 1000);
  const nlohmann::json listed = nlohmann::json::parse(out);
  EXPECT_EQ(listed["version"], *version);
  ASSERT_EQ(listed["tiles"].size(), stored->size());
  for (size_t i = 0; i < stored->size(); ++i) {
    const nlohmann::json& t = listed["tiles"][i];
    const storage::TileInfo& want = (*stored)[i];
    ASSERT_EQ(t["key"]["ix"], want.key.ix) << i;
    ASSERT_EQ(t["key"]["iy"], want.key.iy) << i;
    ASSERT_EQ(t["key"]["iz"], want.key.iz) << i;
    char hash[17];
    std::snprintf(hash, sizeof(hash), "%016llx",
                  static_cast<unsigned long long>(want.content_hash));
    ASSERT_EQ(t["content_hash"], std::string(hash)) << i;
  }
  ASSERT_EQ(
      testing::RunCommand(
          {HYBRIDMAP_CLI_PATH, "diff", "big", "--server", server_->address(), "--from", "0"}, &out),
      0)
      << out.substr(0, 1000);
  EXPECT_NE(out.find("0 -> 1: 100000 added, 0 changed, 0 removed"), std::string::npos) << out;

  v1::ListTilesRequest request;
  request.set_map_id("big");
  grpc::ClientContext context;
  v1::ListTilesResponse response;
  const grpc::Status unary = query_->ListTiles(&context, request, &response);
  EXPECT_EQ(unary.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << unary.error_message();
  EXPECT_NE(unary.error_message().find("use ListTilesStream"), std::string::npos)
      << unary.error_message();
}

}  // namespace
}  // namespace hybridmap
