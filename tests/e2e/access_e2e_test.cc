// Who may do what, through the real hybridmapd (issue 19): every RPC × {no token, bad, expired,
// revoked, robot (own id / other id / other map), operator, admin} answers the exact status code
// of its cell, and nothing a refused call sent is stored. The expected matrix below is written
// from the roles, not read from the server's table (service/access_policy.cc).
#include <grpcpp/create_channel.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <functional>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/access_client.h"
#include "client/client.h"
#include "client/connection.h"
#include "client/scan_message.h"
#include "client/scan_uploader.h"
#include "core/draco_codec.h"
#include "hybridmap/v1/access.grpc.pb.h"
#include "hybridmap/v1/admin.grpc.pb.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "proto/wire.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using grpc::StatusCode;
using testing::ServerProcess;
using testing::TempDir;

constexpr char kAdminToken[] = "e2e-admin-token-0123456789abcdef";
constexpr char kOwnMap[] = "lab";
constexpr char kOtherMap[] = "depot";
constexpr char kRobot[] = "r1";
constexpr int kRpcs = 33;  // every RPC of Admin, Ingest, Query and Access

// The columns of the matrix.
enum Who {
  kNone,
  kBad,
  kExpired,
  kRevoked,
  kRobotOwn,
  kRobotOtherId,
  kRobotOtherMap,
  kOperator,
  kAdmin,
  kWhoCount
};
const char* const kWhoNames[] = {
    "none",     "bad",  "expired", "revoked", "robot own", "robot other id", "robot other map",
    "operator", "admin"};

// One call about `map` as robot `robot`, with `token` ("" none): its status.
using Call = std::function<grpc::Status(grpc::ClientContext*, const std::string& map,
                                        const std::string& robot)>;

struct Row {
  std::string method;
  bool robot = false, op = false, admin = false;  // the roles the issue allows
  bool scoped = true;                             // about one map
  StatusCode allowed;                             // the answer to an allowed call (the handler ran)
  Call call;
};

// Reads a server stream to its end.
template <typename Response>
grpc::Status ReadAll(std::unique_ptr<grpc::ClientReader<Response>> reader) {
  Response message;
  while (reader->Read(&message)) {
  }
  return reader->Finish();
}

class AccessE2ETest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string token_file = dir_.File("admin-token");
    std::ofstream(token_file) << kAdminToken << "\n";
    // Every refusal of the matrix recorded (the default records 20 a second).
    const std::string config = dir_.File("hybridmapd.yaml");
    std::ofstream(config) << "audit_refusals_per_second: 100000\n";
    server_ =
        std::make_unique<ServerProcess>(HYBRIDMAPD_PATH, dir_.File("map.sqlite"), dir_.path());
    // --models none: the built-in library would count among the maps' models, and the test
    // checks that no refused upload added one.
    ASSERT_TRUE(server_->Start(0, {"--admin-token-file", token_file, "--hybrid-pass", "off",
                                   "--models", "none", "--config", config}));
    channel_ = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    admin_ = std::make_unique<client::Client>(Channel(kAdminToken));
    ASSERT_TRUE(admin_->CreateMap(kOwnMap, "").ok());
    ASSERT_TRUE(admin_->CreateMap(kOtherMap, "").ok());
    MakeTokens();
  }

  std::shared_ptr<grpc::Channel> Channel(const std::string& token) {
    client::ConnectionOptions options;
    options.token = token;
    auto channel = client::CreateChannel(server_->address(), options);
    EXPECT_TRUE(channel.ok()) << channel.status();
    return *channel;
  }

  std::string Make(const client::TokenRequest& request) {
    client::AccessClient access(Channel(kAdminToken));
    auto made = access.CreateToken(request);
    EXPECT_TRUE(made.ok()) << made.status();
    return made.ok() ? made->token : "";
  }

  void MakeTokens() {
    tokens_[kNone] = "";
    tokens_[kBad] = "hm_0123456789abcdef_" + std::string(64, 'a');
    tokens_[kRobotOwn] = tokens_[kRobotOtherId] = tokens_[kRobotOtherMap] =
        Make({"robot", kRobot, {kOwnMap}, 0});
    tokens_[kOperator] = Make({"operator", "", {kOwnMap}, 0});
    tokens_[kAdmin] = Make({"admin", "", {}, 0});
    tokens_[kExpired] = Make({"robot", kRobot, {kOwnMap}, 1});
    const std::string revoked = Make({"operator", "", {}, 0});
    tokens_[kRevoked] = revoked;
    client::AccessClient access(Channel(kAdminToken));
    ASSERT_TRUE(access.RevokeToken(revoked.substr(3, 16)).ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(1100));  // kExpired's 1 s runs out
  }

  // The map and robot id a column's call names.
  static std::string MapOf(Who who) { return who == kRobotOtherMap ? kOtherMap : kOwnMap; }
  static std::string RobotOf(Who who) { return who == kRobotOtherId ? "r2" : kRobot; }

  static StatusCode Expected(const Row& row, Who who) {
    switch (who) {
      case kNone:
      case kBad:
      case kExpired:
      case kRevoked:
        return StatusCode::UNAUTHENTICATED;
      case kAdmin:
        return row.admin ? row.allowed : StatusCode::PERMISSION_DENIED;
      case kOperator:
        return row.op ? row.allowed : StatusCode::PERMISSION_DENIED;
      case kRobotOwn:
        return row.robot ? row.allowed : StatusCode::PERMISSION_DENIED;
      case kRobotOtherMap:
        return row.robot && !row.scoped ? row.allowed : StatusCode::PERMISSION_DENIED;
      case kRobotOtherId:  // only an upload names a robot id
        if (!row.robot) return StatusCode::PERMISSION_DENIED;
        return row.method == "Ingest/StreamScans" ? StatusCode::PERMISSION_DENIED : row.allowed;
      default:
        return StatusCode::UNKNOWN;
    }
  }

  std::vector<Row> Rows();

  TempDir dir_;
  std::unique_ptr<ServerProcess> server_;
  std::shared_ptr<grpc::Channel> channel_;  // plain: the test sets the metadata itself
  std::unique_ptr<client::Client> admin_;
  std::string tokens_[kWhoCount];
  int created_maps_ = 0;
};

// A scan whose payload is empty: refused by intake (INVALID_ARGUMENT) once the call is allowed,
// so an allowed upload in the matrix stores nothing either.
grpc::Status UploadEmptyScan(v1::Ingest::Stub* ingest, grpc::ClientContext* context,
                             const std::string& map, const std::string& robot) {
  auto stream = ingest->StreamScans(context);
  v1::ScanUpload upload;
  v1::ScanHeader* header = upload.mutable_header();
  header->set_map_id(map);
  header->set_robot_id(robot);
  header->set_session_id(robot + ".matrix");
  header->set_seq(1);
  header->mutable_odom_pose()->mutable_rotation()->set_w(1.0);
  header->set_payload_bytes(0);
  upload.set_chunk_count(1);
  stream->Write(upload);
  stream->WritesDone();
  v1::ScanAck ack;
  while (stream->Read(&ack)) {
  }
  return stream->Finish();
}

using QueryStub = std::shared_ptr<v1::Query::Stub>;

// A unary query about `map`, its request filled by `fill`.
template <typename Request, typename Response>
Call Unary(QueryStub q,
           grpc::Status (v1::Query::Stub::*method)(grpc::ClientContext*, const Request&, Response*),
           std::function<void(Request*)> fill = nullptr) {
  return [q, method, fill](grpc::ClientContext* c, const std::string& map, const std::string&) {
    Request r;
    r.set_map_id(map);
    if (fill) fill(&r);
    Response out;
    return ((*q).*method)(c, r, &out);
  };
}

// A server-streaming query about `map`, read to its end.
template <typename Request, typename Response>
Call Streamed(QueryStub q,
              std::unique_ptr<grpc::ClientReader<Response>> (v1::Query::Stub::*method)(
                  grpc::ClientContext*, const Request&),
              std::function<void(Request*)> fill = nullptr) {
  return [q, method, fill](grpc::ClientContext* c, const std::string& map, const std::string&) {
    Request r;
    r.set_map_id(map);
    if (fill) fill(&r);
    return ReadAll(((*q).*method)(c, r));
  };
}

void OneKey(v1::TileKey* key) {
  key->set_layer("points");
  key->set_lod(0);
}

void GridOf(v1::GetOccupancyGridRequest* r) {
  r->mutable_bbox()->mutable_min();
  r->mutable_bbox()->mutable_max()->set_x(1.0);
  r->mutable_bbox()->mutable_max()->set_y(1.0);
  r->set_resolution_m(0.1);
}

// A valid scan of a few points 1 m up: an allowed Localize on an empty map is FAILED_PRECONDITION
// (no structure), so the row tells an allowed call from a refused one.
void ScanOf(v1::LocalizeRequest* r) {
  core::PointCloud cloud;
  for (int i = 0; i < 20; ++i) cloud.points.emplace_back(2.0f, 0.1f * static_cast<float>(i), 1.0f);
  const absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(cloud, {});
  if (!encoded.ok()) return;
  client::EncodingToProto(*encoded, r->mutable_encoding());
  r->set_data(encoded->bytes);
}

// The query RPCs on an empty map: every role may read the maps of its scope.
std::vector<Row> QueryRows(QueryStub q) {
  using S = StatusCode;
  using V = v1::Query::Stub;
  return {
      {"Query/ListTiles", true, true, true, true, S::OK, Unary(q, &V::ListTiles)},
      {"Query/ListTilesStream", true, true, true, true, S::OK, Streamed(q, &V::ListTilesStream)},
      {"Query/GetTile", true, true, true, true, S::NOT_FOUND,
       Streamed<v1::GetTileRequest>(q, &V::GetTile,
                                    [](v1::GetTileRequest* r) { OneKey(r->mutable_key()); })},
      {"Query/GetTiles", true, true, true, true, S::NOT_FOUND,
       Streamed<v1::GetTilesRequest>(q, &V::GetTiles,
                                     [](v1::GetTilesRequest* r) { OneKey(r->add_keys()); })},
      {"Query/QueryRegion", true, true, true, true, S::OK, Streamed(q, &V::QueryRegion)},
      {"Query/GetDiff", true, true, true, true, S::OK, Unary(q, &V::GetDiff)},
      {"Query/GetDiffStream", true, true, true, true, S::OK, Streamed(q, &V::GetDiffStream)},
      {"Query/WatchMap", true, true, true, true, S::DEADLINE_EXCEEDED,
       [q](grpc::ClientContext* c, const std::string& map, const std::string&) {
         c->set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(300));
         v1::WatchMapRequest r;  // nothing is committed: an allowed watch waits to its deadline
         r.set_map_id(map);
         r.set_start_at_latest(true);
         return ReadAll(q->WatchMap(c, r));
       }},
      {"Query/GetOccupancyGrid", true, true, true, true, S::OK,
       Unary<v1::GetOccupancyGridRequest, v1::OccupancyGrid>(q, &V::GetOccupancyGrid, GridOf)},
      {"Query/GetOccupancyGridStream", true, true, true, true, S::OK,
       Streamed<v1::GetOccupancyGridRequest>(q, &V::GetOccupancyGridStream, GridOf)},
      {"Query/ListObjects", true, true, true, true, S::OK, Unary(q, &V::ListObjects)},
      {"Query/ListObjectsStream", true, true, true, true, S::OK,
       Streamed(q, &V::ListObjectsStream)},
      {"Query/GetModel", true, true, true, true, S::NOT_FOUND,
       Unary<v1::GetModelRequest, v1::Model>(
           q, &V::GetModel, [](v1::GetModelRequest* r) { r->set_model_id("nope"); })},
      {"Query/GetTrajectory", true, true, true, true, S::OK, Unary(q, &V::GetTrajectory)},
      {"Query/GetTrajectoryStream", true, true, true, true, S::OK,
       Streamed(q, &V::GetTrajectoryStream)},
      {"Query/Localize", true, true, true, true, S::FAILED_PRECONDITION,
       Unary<v1::LocalizeRequest, v1::LocalizeResponse>(q, &V::Localize, ScanOf)},
  };
}

// Token management: admins only.
std::vector<Row> AccessRows(std::shared_ptr<v1::Access::Stub> a) {
  using S = StatusCode;
  return {
      {"Access/CreateToken", false, false, true, false, S::OK,
       [a](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::CreateTokenRequest r;
         r.set_role("operator");
         v1::CreateTokenResponse out;
         return a->CreateToken(c, r, &out);
       }},
      {"Access/ListTokens", false, false, true, false, S::OK,
       [a](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::ListTokensResponse out;
         return a->ListTokens(c, v1::ListTokensRequest(), &out);
       }},
      {"Access/RevokeToken", false, false, true, false, S::NOT_FOUND,
       [a](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::RevokeTokenRequest r;
         r.set_token_id("ffffffffffffffff");
         v1::TokenInfo out;
         return a->RevokeToken(c, r, &out);
       }},
      {"Access/ListAudit", false, false, true, false, S::OK,
       [a](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::ListAuditResponse out;
         return a->ListAudit(c, v1::ListAuditRequest(), &out);
       }},
  };
}

std::vector<Row> AccessE2ETest::Rows() {
  auto admin = std::make_shared<v1::Admin::Stub>(channel_);
  auto ingest = std::make_shared<v1::Ingest::Stub>(channel_);
  auto query = std::make_shared<v1::Query::Stub>(channel_);
  auto access = std::make_shared<v1::Access::Stub>(channel_);
  using S = StatusCode;
  std::vector<Row> rows = {
      {"Admin/CreateMap", false, false, true, true, S::OK,
       [this, admin](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::CreateMapRequest r;
         r.set_map_id("made" + std::to_string(++created_maps_));
         v1::MapSummary out;
         return admin->CreateMap(c, r, &out);
       }},
      {"Admin/ListMaps", true, true, true, false, S::OK,
       [admin](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::ListMapsResponse out;
         return admin->ListMaps(c, v1::ListMapsRequest(), &out);
       }},
      {"Admin/GetMapInfo", true, true, true, true, S::OK,
       [admin](grpc::ClientContext* c, const std::string& map, const std::string&) {
         v1::GetMapInfoRequest r;
         r.set_map_id(map);
         v1::MapInfo out;
         return admin->GetMapInfo(c, r, &out);
       }},
      {"Admin/CompactMap", false, false, true, true, S::OK,
       [admin](grpc::ClientContext* c, const std::string& map, const std::string&) {
         v1::CompactMapRequest r;
         r.set_map_id(map);
         r.set_keep_last(1);
         v1::CompactMapResponse out;
         return admin->CompactMap(c, r, &out);
       }},
      {"Admin/UploadModel", false, true, true, true, S::INVALID_ARGUMENT,
       [admin](grpc::ClientContext* c, const std::string& map, const std::string&) {
         v1::UploadModelRequest r;  // not a PLY: refused by the handler, nothing stored
         r.set_map_id(map);
         r.set_model_id("chair-x");
         r.set_class_name("chair");
         r.set_mesh_ply("not a mesh");
         v1::ModelInfo out;
         return admin->UploadModel(c, r, &out);
       }},
      {"Admin/ListModels", true, true, true, true, S::OK,
       [admin](grpc::ClientContext* c, const std::string& map, const std::string&) {
         v1::ListModelsRequest r;
         r.set_map_id(map);
         v1::ListModelsResponse out;
         return admin->ListModels(c, r, &out);
       }},
      {"Admin/RebuildHybrid", false, false, true, true, S::FAILED_PRECONDITION,
       [admin](grpc::ClientContext* c, const std::string& map, const std::string&) {
         v1::RebuildHybridRequest r;  // the map has no version yet
         r.set_map_id(map);
         v1::RebuildHybridResponse out;
         return admin->RebuildHybrid(c, r, &out);
       }},
      {"Admin/Backup", false, false, true, false, S::OK,
       [this, admin](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::BackupRequest r;
         r.set_name("backup" + std::to_string(++created_maps_));
         v1::BackupResponse out;
         return admin->Backup(c, r, &out);
       }},
      {"Admin/CheckIntegrity", false, false, true, false, S::OK,
       [admin](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::CheckIntegrityResponse out;
         return admin->CheckIntegrity(c, v1::CheckIntegrityRequest(), &out);
       }},
      {"Admin/DeleteMap", false, false, true, true, S::NOT_FOUND,
       [admin](grpc::ClientContext* c, const std::string&, const std::string&) {
         v1::DeleteMapRequest r;  // an unknown map: the admin's call runs, nothing is deleted
         r.set_map_id("gone");
         r.set_force(true);
         v1::DeleteMapResponse out;
         return admin->DeleteMap(c, r, &out);
       }},
      {"Admin/ListSessions", false, true, true, true, S::OK,
       [admin](grpc::ClientContext* c, const std::string& map, const std::string&) {
         v1::ListSessionsRequest r;
         r.set_map_id(map);
         v1::ListSessionsResponse out;
         return admin->ListSessions(c, r, &out);
       }},
      {"Ingest/StreamScans", true, false, true, true, S::INVALID_ARGUMENT,
       [ingest](grpc::ClientContext* c, const std::string& map, const std::string& robot) {
         return UploadEmptyScan(ingest.get(), c, map, robot);
       }},
      {"Ingest/GetSessionState", true, false, true, true, S::OK,
       [ingest](grpc::ClientContext* c, const std::string& map, const std::string& robot) {
         v1::GetSessionStateRequest r;
         r.set_map_id(map);
         r.set_session_id(robot + ".matrix");
         v1::SessionState out;
         return ingest->GetSessionState(c, r, &out);
       }},
  };
  for (Row& row : QueryRows(query)) rows.push_back(std::move(row));
  for (Row& row : AccessRows(access)) rows.push_back(std::move(row));
  return rows;
}

std::string CodeName(StatusCode code) {
  static const std::map<StatusCode, std::string> kNames = {
      {StatusCode::OK, "OK"},
      {StatusCode::INVALID_ARGUMENT, "INVALID_ARGUMENT"},
      {StatusCode::DEADLINE_EXCEEDED, "DEADLINE_EXCEEDED"},
      {StatusCode::NOT_FOUND, "NOT_FOUND"},
      {StatusCode::PERMISSION_DENIED, "PERMISSION_DENIED"},
      {StatusCode::FAILED_PRECONDITION, "FAILED_PRECONDITION"},
      {StatusCode::OUT_OF_RANGE, "OUT_OF_RANGE"},
      {StatusCode::UNAUTHENTICATED, "UNAUTHENTICATED"}};
  auto it = kNames.find(code);
  return it != kNames.end() ? it->second : std::to_string(static_cast<int>(code));
}

TEST_F(AccessE2ETest, EveryRpcTimesEveryIdentityAnswersItsCell) {
  const std::vector<Row> rows = Rows();
  std::ostringstream matrix;
  int cells = 0;
  for (const Row& row : rows) {
    matrix << row.method;
    for (int w = 0; w < kWhoCount; ++w) {
      const Who who = static_cast<Who>(w);
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
      if (!tokens_[who].empty()) context.AddMetadata("authorization", "Bearer " + tokens_[who]);
      const grpc::Status got = row.call(&context, MapOf(who), RobotOf(who));
      EXPECT_EQ(CodeName(got.error_code()), CodeName(Expected(row, who)))
          << row.method << " as " << kWhoNames[who] << ": " << got.error_message();
      matrix << " | " << kWhoNames[who] << " " << CodeName(got.error_code());
      ++cells;
    }
    matrix << "\n";
  }
  std::cout << matrix.str();
  EXPECT_EQ(cells, kRpcs * kWhoCount);
}

TEST_F(AccessE2ETest, RefusedCallsStoreNothingAndAreAudited) {
  for (const Row& row : Rows()) {
    for (Who who : {kNone, kBad, kExpired, kRevoked, kRobotOtherId, kRobotOtherMap, kOperator}) {
      if (Expected(row, who) == row.allowed) continue;  // only the refused cells
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
      if (!tokens_[who].empty()) context.AddMetadata("authorization", "Bearer " + tokens_[who]);
      ASSERT_FALSE(row.call(&context, MapOf(who), RobotOf(who)).ok()) << row.method;
    }
  }
  // No map, scan, session or model came from them.
  auto maps = admin_->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  ASSERT_EQ(maps->size(), 2u);
  for (const char* map : {kOwnMap, kOtherMap}) {
    auto info = admin_->GetMapInfo(map);
    ASSERT_TRUE(info.ok()) << info.status();
    EXPECT_EQ(info->scans, 0u) << map;
    EXPECT_EQ(info->sessions, 0u) << map;
    EXPECT_EQ(info->models, 0u) << map;
  }
  client::AccessClient access(Channel(kAdminToken));
  auto tokens = access.ListTokens();
  ASSERT_TRUE(tokens.ok());
  EXPECT_EQ(tokens->size(), 5u);  // robot, operator, admin, expired, revoked: none added
  // Each refusal is in the audit trail with who, what, peer and code.
  auto audit = access.ListAudit(0, 0);
  ASSERT_TRUE(audit.ok()) << audit.status();
  const std::string robot_id = tokens_[kRobotOwn].substr(3, 16);
  int unauthenticated = 0, denied = 0;
  std::set<std::string> robot_denials;
  for (const client::AuditEntry& e : *audit) {
    EXPECT_NE(e.peer.find("127.0.0.1"), std::string::npos) << e.peer;
    if (e.code == static_cast<int>(StatusCode::UNAUTHENTICATED)) ++unauthenticated;
    if (e.code == static_cast<int>(StatusCode::PERMISSION_DENIED)) {
      ++denied;
      if (e.method == "/hybridmap.v1.Ingest/StreamScans" && e.principal == robot_id) {
        robot_denials.insert(e.target);  // which map / robot the robot token tried
      }
    }
  }
  EXPECT_EQ(unauthenticated, kRpcs * 4);
  EXPECT_GT(denied, 0);
  EXPECT_EQ(robot_denials, (std::set<std::string>{"lab/r2", "depot/r1"}));
}

// One scan of 1000 points along a line 1 m ahead.
class OneScan : public client::ScanSource {
 public:
  size_t size() const override { return 1; }
  absl::StatusOr<client::Scan> Get(size_t) override {
    client::Scan scan;
    scan.stamp_ns = 1;
    for (int i = 0; i < 1000; ++i) scan.cloud.points.emplace_back(0.01f * i, 1.0f, 0.5f);
    return scan;
  }
};

TEST_F(AccessE2ETest, ARobotUploadsAsItselfAndTheTokenRecordsItsUse) {
  client::Client robot(Channel(tokens_[kRobotOwn]));
  client::UploadOptions options;
  options.wait_for_registration = false;
  client::ScanUploader uploader(robot, {kOwnMap, kRobot, "r1.run"}, options);
  OneScan source;
  const client::UploadResult result = uploader.Run(source);
  ASSERT_TRUE(result.status.ok()) << result.status;
  auto info = admin_->GetMapInfo(kOwnMap);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->scans, 1u);
  ASSERT_EQ(info->robot_ids.size(), 1u);
  EXPECT_EQ(info->robot_ids[0], kRobot);

  // As another robot id the same uploader is refused, and nothing more is stored.
  client::ScanUploader as_other(robot, {kOwnMap, "r2", "r2.run"}, options);
  const client::UploadResult refused = as_other.Run(source);
  EXPECT_EQ(refused.status.code(), absl::StatusCode::kPermissionDenied) << refused.status;
  info = admin_->GetMapInfo(kOwnMap);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->scans, 1u);

  client::AccessClient access(Channel(kAdminToken));
  auto tokens = access.ListTokens();
  ASSERT_TRUE(tokens.ok());
  const std::string id = tokens_[kRobotOwn].substr(3, 16);
  bool found = false;
  for (const client::TokenInfo& t : *tokens) {
    if (t.token_id != id) continue;
    found = true;
    EXPECT_GT(t.last_used_ns, t.created_ns);
    EXPECT_EQ(t.created_by, "bootstrap");
    EXPECT_EQ(t.maps, std::vector<std::string>{kOwnMap});
  }
  EXPECT_TRUE(found);
}

TEST_F(AccessE2ETest, TheCliMakesListsRevokesTokensAndShowsTheAudit) {
  const std::string cli = HYBRIDMAP_CLI_PATH;
  const std::string server = " --server " + server_->address();
  const std::string admin = std::string(" --token ") + kAdminToken;
  std::string out;
  ASSERT_EQ(testing::RunCommand({"/bin/sh", "-c",
                                 cli +
                                     " admin token create --role robot --robot r9 --maps lab "
                                     "--expires 30d" +
                                     server + admin},
                                &out),
            0);
  // The token alone on stdout, once.
  ASSERT_EQ(out.rfind("hm_", 0), 0u) << out;
  const std::string token = out.substr(0, out.find('\n'));
  EXPECT_EQ(token.size(), 3u + 16 + 1 + 64);
  // Usable at once, through $HYBRIDMAP_TOKEN, and only for its map.
  EXPECT_EQ(
      testing::RunCommand(
          {"/bin/sh", "-c", "HYBRIDMAP_TOKEN=" + token + " " + cli + " map list" + server}, &out),
      0);
  EXPECT_NE(out.find("lab"), std::string::npos) << out;
  EXPECT_EQ(out.find("depot"), std::string::npos) << out;
  ASSERT_EQ(
      testing::RunCommand({"/bin/sh", "-c", cli + " admin token list" + server + admin}, &out), 0);
  const std::string id = token.substr(3, 16);
  EXPECT_NE(out.find(id + "\trobot\tr9\tlab\tactive\tbootstrap"), std::string::npos) << out;
  EXPECT_EQ(out.find(token.substr(20)), std::string::npos) << "the secret is never listed";
  ASSERT_EQ(testing::RunCommand(
                {"/bin/sh", "-c", cli + " admin token revoke " + id + server + admin}, &out),
            0);
  // Revoked: the next call is refused, with the CLI's failure code and the server's reason.
  EXPECT_EQ(testing::RunCommand(
                {"/bin/sh", "-c", cli + " map list --token " + token + server + " 2>&1"}, &out),
            1);
  EXPECT_NE(out.find("was revoked (UNAUTHENTICATED)"), std::string::npos) << out;
  ASSERT_EQ(testing::RunCommand({"/bin/sh", "-c", cli + " admin audit --since 1h" + server + admin},
                                &out),
            0);
  EXPECT_NE(out.find("bootstrap\t/hybridmap.v1.Access/RevokeToken\t" + id), std::string::npos)
      << out;
  // The refusal of the revoked token names it (its secret matched) and says why.
  EXPECT_NE(out.find(id + "\t/hybridmap.v1.Admin/ListMaps\t-\t"), std::string::npos) << out;
  EXPECT_NE(out.find("\t16\ttoken " + id + " was revoked"), std::string::npos) << out;
  EXPECT_EQ(testing::RunCommand({"/bin/sh", "-c", cli + " admin audit --since 1y" + server + admin},
                                &out),
            2);
}

// Admin.DeleteMap and Admin.ListSessions through hybridmapd and the CLI: the robot's session is
// listed, the map and all of it deleted (audited), NOT_FOUND a second time, and the name made
// again is an empty map into which the robot's token (scoped to the name) uploads again.
TEST_F(AccessE2ETest, TheCliListsSessionsAndDeletesAMap) {
  client::Client robot(Channel(tokens_[kRobotOwn]));
  client::UploadOptions options;
  options.wait_for_registration = true;
  client::ScanUploader uploader(robot, {kOwnMap, kRobot, "r1.run"}, options);
  OneScan source;
  ASSERT_TRUE(uploader.Run(source).status.ok());
  const std::string cli = HYBRIDMAP_CLI_PATH;
  const std::string server = " --server " + server_->address();
  const std::string admin = std::string(" --token ") + kAdminToken;
  std::string out;
  ASSERT_EQ(testing::RunCommand(
                {"/bin/sh", "-c", cli + " admin sessions --map " + kOwnMap + server + admin}, &out),
            0);
  EXPECT_NE(out.find(std::string(kOwnMap) + "\tr1.run\tr1\tclosed\t1\t"), std::string::npos) << out;
  // An operator lists its map's sessions; a robot may not.
  EXPECT_EQ(
      testing::RunCommand(
          {"/bin/sh", "-c", cli + " admin sessions" + server + " --token " + tokens_[kOperator]},
          &out),
      0);
  EXPECT_NE(out.find("r1.run"), std::string::npos) << out;
  EXPECT_EQ(testing::RunCommand({"/bin/sh", "-c",
                                 cli + " admin delete-map " + kOwnMap + server + " --token " +
                                     tokens_[kOperator] + " 2>&1"},
                                &out),
            1);
  EXPECT_NE(out.find("PERMISSION_DENIED"), std::string::npos) << out;

  ASSERT_EQ(testing::RunCommand(
                {"/bin/sh", "-c", cli + " admin delete-map " + kOwnMap + server + admin}, &out),
            0);
  EXPECT_NE(out.find("deleted map lab: 1 sessions, 1 scans"), std::string::npos) << out;
  EXPECT_EQ(admin_->GetMapInfo(kOwnMap).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(admin_->GetMapInfo(kOtherMap).ok());
  EXPECT_EQ(
      testing::RunCommand(
          {"/bin/sh", "-c", cli + " admin delete-map " + kOwnMap + server + admin + " 2>&1"}, &out),
      1);
  EXPECT_NE(out.find("NOT_FOUND"), std::string::npos) << out;
  // The robot's token names the map still: NOT_FOUND for it until the name is made again.
  EXPECT_EQ(robot.GetMapInfo(kOwnMap).status().code(), absl::StatusCode::kNotFound);
  ASSERT_TRUE(admin_->CreateMap(kOwnMap, "").ok());
  auto info = admin_->GetMapInfo(kOwnMap);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->scans, 0u);
  client::ScanUploader again(robot, {kOwnMap, kRobot, "r1.run"}, options);
  const client::UploadResult uploaded = again.Run(source);
  ASSERT_TRUE(uploaded.status.ok()) << uploaded.status;
  EXPECT_EQ(uploaded.summary.skipped_by_resume, 0u);
  info = admin_->GetMapInfo(kOwnMap);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->scans, 1u);

  client::AccessClient access(Channel(kAdminToken));
  auto audit = access.ListAudit(0, 0);
  ASSERT_TRUE(audit.ok());
  std::vector<int> codes;
  for (const client::AuditEntry& e : *audit) {
    if (e.method == "/hybridmap.v1.Admin/DeleteMap" && e.target == kOwnMap) codes.push_back(e.code);
  }
  // The operator's refusal is a row of its own (refused by role, before the map is looked at).
  EXPECT_EQ(codes, (std::vector<int>{0, static_cast<int>(StatusCode::NOT_FOUND)}));
}

// With the default bound (20 refusals recorded a second), a flood of bad calls writes few rows,
// and the rows that are written count the others: nothing is lost from the tally.
TEST(AccessAuditBoundTest, AFloodOfRefusalsIsCountedNotWrittenRowByRow) {
  TempDir dir;
  std::ofstream(dir.File("admin-token")) << kAdminToken << "\n";
  ServerProcess server(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  ASSERT_TRUE(
      server.Start(0, {"--admin-token-file", dir.File("admin-token"), "--hybrid-pass", "off"}));
  constexpr int kFlood = 60;
  client::Client anonymous(client::CreateChannel(server.address()));
  for (int i = 0; i < kFlood; ++i) {
    ASSERT_EQ(anonymous.ListMaps().status().code(), absl::StatusCode::kUnauthenticated);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));
  ASSERT_EQ(anonymous.ListMaps().status().code(), absl::StatusCode::kUnauthenticated);

  client::ConnectionOptions admin;
  admin.token = kAdminToken;
  auto channel = client::CreateChannel(server.address(), admin);
  ASSERT_TRUE(channel.ok());
  auto rows = client::AccessClient(*channel).ListAudit(0, 0);
  ASSERT_TRUE(rows.ok()) << rows.status();
  int recorded = 0, counted = 0;
  for (const client::AuditEntry& e : *rows) {
    ASSERT_EQ(e.code, static_cast<int>(StatusCode::UNAUTHENTICATED)) << e.message;
    ++recorded;
    const size_t at = e.message.find("(and ");
    if (at != std::string::npos) counted += std::stoi(e.message.substr(at + 5));
  }
  EXPECT_LT(recorded, kFlood);  // bounded: at most 20 a second were written
  EXPECT_GT(counted, 0);
  EXPECT_EQ(recorded + counted, kFlood + 1);
  EXPECT_EQ(server.Terminate(), 0);
}

// A stream of `robot` into `map` that has stored one scan (its RECEIVED ack read): the server
// has admitted it and counts it against its token's quota until it ends.
struct OpenStream {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReaderWriter<v1::ScanUpload, v1::ScanAck>> stream;
};

std::unique_ptr<OpenStream> StreamOneScan(v1::Ingest::Stub* ingest, const std::string& token,
                                          const std::string& session) {
  auto open = std::make_unique<OpenStream>();
  open->context.AddMetadata("authorization", "Bearer " + token);
  open->stream = ingest->StreamScans(&open->context);
  core::PointCloud cloud;
  for (int i = 0; i < 200; ++i) cloud.points.emplace_back(2.0f, 0.01f * i, 0.5f);
  auto encoded = core::EncodeDraco(cloud, {});
  EXPECT_TRUE(encoded.ok());
  client::ScanHeaderFields fields{kOwnMap, kRobot, session, 1,
                                  1,       {},     {},      v1::SENSOR_KIND_TOF_CAMERA};
  auto uploads = client::BuildScanUploads(fields, encoded.value_or(core::EncodedCloud{}));
  EXPECT_TRUE(uploads.ok());
  for (const v1::ScanUpload& m : uploads.value_or(std::vector<v1::ScanUpload>{})) {
    open->stream->Write(m);
  }
  return open;
}

// A WatchMap stream of `token` (raw, never read by the test) that ends at `deadline_s`.
struct OpenWatch {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReader<v1::MapEvent>> stream;
};

std::unique_ptr<OpenWatch> Watch(v1::Query::Stub* query, const std::string& token, int deadline_s) {
  auto open = std::make_unique<OpenWatch>();
  open->context.AddMetadata("authorization", "Bearer " + token);
  open->context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(deadline_s));
  v1::WatchMapRequest request;
  request.set_map_id(kOwnMap);
  request.set_start_at_latest(true);
  open->stream = query->WatchMap(&open->context, request);
  return open;
}

// How a short watch of `token` ends: DEADLINE_EXCEEDED when it was admitted (no event came),
// RESOURCE_EXHAUSTED when its quota refused it; the hint with it.
std::pair<grpc::Status, std::string> ShortWatch(v1::Query::Stub* query, const std::string& token) {
  std::unique_ptr<OpenWatch> watch = Watch(query, token, 2);
  v1::MapEvent event;
  while (watch->stream->Read(&event)) {
  }
  const grpc::Status status = watch->stream->Finish();
  const auto& trailers = watch->context.GetServerTrailingMetadata();
  const auto hint = trailers.find(wire::kRetryAfterMsKey);
  return {status,
          hint == trailers.end() ? "" : std::string(hint->second.data(), hint->second.size())};
}

// hybridmapd with the admin token and a quota of 2 (`config`), map kOwnMap and a robot token for
// it.
class AccessQuotaTest : public ::testing::Test {
 protected:
  void StartServer(const std::string& config) {
    std::ofstream(dir_.File("admin-token")) << kAdminToken << "\n";
    std::ofstream(dir_.File("hybridmapd.yaml")) << config;
    server_ =
        std::make_unique<ServerProcess>(HYBRIDMAPD_PATH, dir_.File("map.sqlite"), dir_.path());
    ASSERT_TRUE(server_->Start(0, {"--admin-token-file", dir_.File("admin-token"), "--hybrid-pass",
                                   "off", "--config", dir_.File("hybridmapd.yaml")}));
    client::ConnectionOptions as_admin;
    as_admin.token = kAdminToken;
    admin_channel_ = client::CreateChannel(server_->address(), as_admin);
    ASSERT_TRUE(admin_channel_.ok());
    ASSERT_TRUE(client::Client(*admin_channel_).CreateMap(kOwnMap, "").ok());
    auto robot = client::AccessClient(*admin_channel_).CreateToken({"robot", kRobot, {kOwnMap}, 0});
    ASSERT_TRUE(robot.ok()) << robot.status();
    robot_ = *std::move(robot);
  }

  // A channel that sends the robot's token.
  std::shared_ptr<grpc::Channel> RobotChannel() const {
    client::ConnectionOptions as_robot;
    as_robot.token = robot_.token;
    auto channel = client::CreateChannel(server_->address(), as_robot);
    EXPECT_TRUE(channel.ok()) << channel.status();
    return channel.value_or(nullptr);
  }

  TempDir dir_;
  std::unique_ptr<ServerProcess> server_;
  absl::StatusOr<std::shared_ptr<grpc::Channel>> admin_channel_;
  client::NewToken robot_;
};

// Per-identity watcher quota (before: only the global cap of 64, which watchers that never read
// filled for everyone): with max_watchers_per_token 2 a token's third concurrent WatchMap is
// RESOURCE_EXHAUSTED with the retry hint; another token is not held by it, nor are the token's
// ingest streams; once one watch ends the token watches again.
TEST_F(AccessQuotaTest, AThirdConcurrentWatcherOfATokenIsRefusedWithAHint) {
  ASSERT_NO_FATAL_FAILURE(StartServer("max_watchers_per_token: 2\n"));
  ServerProcess& server = *server_;
  const client::NewToken* robot = &robot_;
  auto query =
      v1::Query::NewStub(grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));

  std::vector<std::unique_ptr<OpenWatch>> held;
  held.push_back(Watch(query.get(), robot->token, 120));
  held.push_back(Watch(query.get(), robot->token, 120));
  // Refused once the server holds both (until then a short watch is admitted and times out).
  std::pair<grpc::Status, std::string> third;
  for (int attempt = 0; attempt < 20; ++attempt) {
    third = ShortWatch(query.get(), robot->token);
    if (third.first.error_code() != StatusCode::DEADLINE_EXCEEDED) break;
  }
  EXPECT_EQ(third.first.error_code(), StatusCode::RESOURCE_EXHAUSTED)
      << third.first.error_message();
  EXPECT_NE(third.first.error_message().find(
                "has 2 WatchMap streams open, its limit (max_watchers_per_token); retry in 2000 "
                "ms or end one"),
            std::string::npos)
      << third.first.error_message();
  EXPECT_EQ(third.second, "2000");
  // Another token watches; the robot's uploads are not its watchers' quota.
  EXPECT_EQ(ShortWatch(query.get(), kAdminToken).first.error_code(), StatusCode::DEADLINE_EXCEEDED);
  auto ingest = v1::Ingest::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  std::unique_ptr<OpenStream> upload = StreamOneScan(ingest.get(), robot->token, "r1.w");
  v1::ScanAck ack;
  EXPECT_TRUE(upload->stream->Read(&ack));
  upload->stream->WritesDone();
  while (upload->stream->Read(&ack)) {
  }
  EXPECT_TRUE(upload->stream->Finish().ok());
  // One watch ends: the token watches again (once its handler has seen the cancellation).
  held[0]->context.TryCancel();
  held[0]->stream->Finish();
  grpc::Status again;
  for (int attempt = 0; attempt < 100; ++attempt) {
    again = ShortWatch(query.get(), robot->token).first;
    if (again.error_code() != StatusCode::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_EQ(again.error_code(), StatusCode::DEADLINE_EXCEEDED) << again.error_message();
  held[1]->context.TryCancel();
  held[1]->stream->Finish();
  EXPECT_EQ(server.Terminate(), 0);
}

// Per-identity quota: with max_streams_per_token 2 a robot token's third concurrent stream is
// RESOURCE_EXHAUSTED with the retry hint (message and trailing metadata), audited; another token
// is not held by it; once one stream ends the token streams again, and the uploader, refused
// meanwhile, waits as hinted and gets through.
TEST_F(AccessQuotaTest, AThirdConcurrentStreamOfATokenWaitsAsHinted) {
  ASSERT_NO_FATAL_FAILURE(StartServer("max_streams_per_token: 2\n"));
  ServerProcess& server = *server_;
  const absl::StatusOr<std::shared_ptr<grpc::Channel>>& admin_channel = admin_channel_;
  const client::NewToken* robot = &robot_;
  auto channel = grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials());
  auto ingest = v1::Ingest::NewStub(channel);

  std::vector<std::unique_ptr<OpenStream>> held;
  for (const char* session : {"r1.a", "r1.b"}) {
    held.push_back(StreamOneScan(ingest.get(), robot->token, session));
    v1::ScanAck ack;
    ASSERT_TRUE(held.back()->stream->Read(&ack)) << session;  // admitted and stored
  }
  std::unique_ptr<OpenStream> third = StreamOneScan(ingest.get(), robot->token, "r1.c");
  third->stream->WritesDone();
  v1::ScanAck ack;
  while (third->stream->Read(&ack)) {
  }
  const grpc::Status refused = third->stream->Finish();
  EXPECT_EQ(refused.error_code(), StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_NE(refused.error_message().find("has 2 ingest streams open, its limit"), std::string::npos)
      << refused.error_message();
  const auto hint = third->context.GetServerTrailingMetadata().find(wire::kRetryAfterMsKey);
  ASSERT_NE(hint, third->context.GetServerTrailingMetadata().end());
  EXPECT_EQ(std::string(hint->second.data(), hint->second.size()), "2000");
  // The admin's own stream is not the robot's quota.
  std::unique_ptr<OpenStream> admin_stream = StreamOneScan(ingest.get(), kAdminToken, "r1.d");
  ASSERT_TRUE(admin_stream->stream->Read(&ack));
  admin_stream->stream->WritesDone();
  while (admin_stream->stream->Read(&ack)) {
  }
  EXPECT_TRUE(admin_stream->stream->Finish().ok());

  // The uploader as the robot, refused while both streams stay open, gets through once one ends.
  client::ConnectionOptions as_robot;
  as_robot.token = robot->token;
  auto robot_channel = client::CreateChannel(server.address(), as_robot);
  ASSERT_TRUE(robot_channel.ok());
  client::Client robot_client(*robot_channel);
  client::UploadOptions options;
  options.wait_for_registration = false;
  std::thread release([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    held[0]->stream->WritesDone();
    v1::ScanAck drained;
    while (held[0]->stream->Read(&drained)) {
    }
    held[0]->stream->Finish();
  });
  OneScan source;
  const client::UploadResult uploaded =
      client::ScanUploader(robot_client, {kOwnMap, kRobot, "r1.e"}, options).Run(source);
  release.join();
  EXPECT_TRUE(uploaded.status.ok()) << uploaded.status;
  EXPECT_GE(uploaded.summary.retries, 1u) << "the uploader was never refused";
  held[1]->context.TryCancel();
  held[1]->stream->Finish();

  auto audit = client::AccessClient(*admin_channel).ListAudit(0, 0);
  ASSERT_TRUE(audit.ok());
  int quota_refusals = 0;
  for (const client::AuditEntry& e : *audit) {
    if (e.code == static_cast<int>(StatusCode::RESOURCE_EXHAUSTED)) ++quota_refusals;
  }
  EXPECT_GE(quota_refusals, 2);  // the third stream, and the uploader's first try
  EXPECT_EQ(server.Terminate(), 0);
}

// A room seen from the same pose: floor, three walls and two boxes, 4000 points, the same in every
// scan of a run (so every payload has the same size).
core::PointCloud RoomScan() {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  core::PointCloud cloud;
  for (int i = 0; i < 4000; ++i) {
    const float a = u(rng), b = u(rng);
    const Eigen::Vector3f walls[] = {
        {6 * a - 3, 4 * b - 2, -0.3f},  {6 * a - 3, -2.0f, 2.5f * b},
        {-3.0f, 4 * a - 2, 2.5f * b},   {3.0f, 4 * a - 2, 2.5f * b},
        {a - 1, 1.0f, 1.2f * b - 0.3f}, {1.5f, a - 1, 0.8f * b - 0.3f}};
    cloud.points.push_back(walls[i % 6]);
  }
  return cloud;
}

class RunOfScans : public client::ScanSource {
 public:
  explicit RunOfScans(size_t n) : n_(n) {}
  size_t size() const override { return n_; }
  absl::StatusOr<client::Scan> Get(size_t i) override {
    client::Scan scan;
    scan.stamp_ns = static_cast<int64_t>(i + 1) * 100'000'000;
    scan.cloud = RoomScan();
    return scan;
  }

 private:
  size_t n_;
};

// Writes scans 1..n of `session` on one stream as fast as it may, reads the acks and the end:
// the RECEIVED acks, the status and the retry hint ("" none).
struct RawUpload {
  size_t received = 0;
  grpc::Status status;
  std::string hint;
};

RawUpload UploadRaw(v1::Ingest::Stub* ingest, const std::string& token, const std::string& session,
                    uint64_t n) {
  grpc::ClientContext context;
  context.AddMetadata("authorization", "Bearer " + token);
  auto stream = ingest->StreamScans(&context);
  auto encoded = core::EncodeDraco(RoomScan(), client::UploadOptions{}.encode);
  EXPECT_TRUE(encoded.ok());
  for (uint64_t seq = 1; seq <= n; ++seq) {
    client::ScanHeaderFields fields{kOwnMap,
                                    kRobot,
                                    session,
                                    seq,
                                    static_cast<int64_t>(seq),
                                    {},
                                    {},
                                    v1::SENSOR_KIND_TOF_CAMERA};
    auto uploads = client::BuildScanUploads(fields, encoded.value_or(core::EncodedCloud{}));
    EXPECT_TRUE(uploads.ok());
    for (const v1::ScanUpload& m : uploads.value_or(std::vector<v1::ScanUpload>{})) {
      if (!stream->Write(m)) break;
    }
  }
  stream->WritesDone();
  RawUpload out;
  v1::ScanAck ack;
  while (stream->Read(&ack)) {
    if (ack.state() == v1::SCAN_STATE_RECEIVED) ++out.received;
  }
  out.status = stream->Finish();
  const auto& trailers = context.GetServerTrailingMetadata();
  const auto hint = trailers.find(wire::kRetryAfterMsKey);
  if (hint != trailers.end()) out.hint = std::string(hint->second.data(), hint->second.size());
  return out;
}

// The audit rows with code RESOURCE_EXHAUSTED whose message has `text`.
int QuotaRefusals(const std::shared_ptr<grpc::Channel>& admin, const std::string& text) {
  auto audit = client::AccessClient(admin).ListAudit(0, 0);
  EXPECT_TRUE(audit.ok()) << audit.status();
  int refusals = 0;
  for (const client::AuditEntry& e : audit.value_or(std::vector<client::AuditEntry>{})) {
    if (e.code == static_cast<int>(StatusCode::RESOURCE_EXHAUSTED) &&
        e.message.find(text) != std::string::npos) {
      ++refusals;
    }
  }
  return refusals;
}

// Per-identity scan rate: at 2 scans/s in bursts of 2, a stream that writes 8 scans at once is
// refused at a scan's header with RESOURCE_EXHAUSTED, the wait (at most 500 ms) in the message and
// the trailing metadata, audited, and nothing of the refused scan stored. The real uploader, at
// the same quota, is refused too, waits as hinted, resumes at the first missing seq and stores all
// 12 scans of its run exactly once, each registered.
TEST_F(AccessQuotaTest, ScansOverTheRateOfATokenAreRefusedWithAHintAndTheUploaderSendsThemLater) {
  ASSERT_NO_FATAL_FAILURE(
      StartServer("max_scans_per_second_per_token: 2\nmax_scan_burst_per_token: 2\n"));
  client::Client robot(RobotChannel());
  client::Client admin(*admin_channel_);

  auto ingest = v1::Ingest::NewStub(
      grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  const RawUpload raw = UploadRaw(ingest.get(), robot_.token, "r1.raw", 8);
  EXPECT_EQ(raw.status.error_code(), StatusCode::RESOURCE_EXHAUSTED) << raw.status.error_message();
  EXPECT_NE(raw.status.error_message().find(
                "is over its rate of 2 scans/s in bursts of 2 (max_scans_per_second_per_token, "
                "max_scan_burst_per_token); retry in "),
            std::string::npos)
      << raw.status.error_message();
  ASSERT_FALSE(raw.hint.empty());
  EXPECT_GT(std::stoi(raw.hint), 0);
  EXPECT_LE(std::stoi(raw.hint), 500);
  EXPECT_GE(raw.received, 2u);  // the burst
  EXPECT_LT(raw.received, 8u);
  auto state = admin.GetSessionState(kOwnMap, "r1.raw");
  ASSERT_TRUE(state.ok()) << state.status();
  EXPECT_EQ(state->scan_count, raw.received);  // the refused scan and those after it: nothing
  EXPECT_EQ(state->last_seq, raw.received);

  constexpr size_t kScans = 12;
  RunOfScans source(kScans);
  client::UploadOptions options;
  const client::UploadResult uploaded =
      client::ScanUploader(robot, {kOwnMap, kRobot, "r1.rate"}, options).Run(source);
  ASSERT_TRUE(uploaded.status.ok()) << uploaded.status;
  EXPECT_GE(uploaded.summary.retries, 1u) << "the uploader was never refused";
  EXPECT_EQ(uploaded.summary.duplicates, 0u);
  state = admin.GetSessionState(kOwnMap, "r1.rate");
  ASSERT_TRUE(state.ok()) << state.status();
  EXPECT_EQ(state->scan_count, kScans);
  EXPECT_EQ(state->first_missing_seq, kScans + 1);
  // Every scan registered once: the session's trajectory has each seq once, none pending (the
  // registration acks of a refused stream are not sent: the map has them).
  absl::StatusOr<client::Trajectory> trajectory;
  bool pending = true;
  for (int poll = 0; poll < 600 && pending; ++poll) {
    trajectory = admin.GetTrajectory({kOwnMap, "r1.rate", "", 0});
    ASSERT_TRUE(trajectory.ok()) << trajectory.status();
    pending = trajectory->poses.size() != kScans;
    for (const client::TrajectoryPose& pose : trajectory->poses) {
      pending = pending || pose.state == client::ScanState::kReceived;
    }
    if (pending) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_EQ(trajectory->poses.size(), kScans);
  std::set<uint64_t> seqs;
  for (const client::TrajectoryPose& pose : trajectory->poses) {
    seqs.insert(pose.seq);
    EXPECT_EQ(pose.state, client::ScanState::kRegistered) << "seq " << pose.seq;
  }
  EXPECT_EQ(seqs.size(), kScans);
  EXPECT_EQ(*seqs.begin(), 1u);
  EXPECT_EQ(*seqs.rbegin(), kScans);
  // The raw stream's refusal and the uploader's.
  EXPECT_GE(QuotaRefusals(*admin_channel_, "max_scans_per_second_per_token"), 2);
  EXPECT_EQ(server_->Terminate(), 0);
}

// Per-identity bytes a day: with room for 3.5 scans of the run, the uploader stores 3, is refused
// at the header of the 4th with RESOURCE_EXHAUSTED naming the quota, and stops at once (the wait,
// until the hour of the first scan leaves the 24 h window, is longer than it waits): nothing of
// the 4th is stored, the refusal is audited, and a raw stream is told the wait (23..24 h). Another
// token is not held by it.
TEST_F(AccessQuotaTest, TheBytesOfADayStopTheUploadAtTheScanOverThemAndNothingOfItIsStored) {
  auto encoded = core::EncodeDraco(RoomScan(), client::UploadOptions{}.encode);
  ASSERT_TRUE(encoded.ok());
  const uint64_t scan_bytes = encoded->bytes.size();
  const uint64_t limit = 3 * scan_bytes + scan_bytes / 2;
  ASSERT_NO_FATAL_FAILURE(
      StartServer("max_ingest_bytes_per_day_per_token: " + std::to_string(limit) + "\n"));
  client::Client robot(RobotChannel());
  client::Client admin(*admin_channel_);

  RunOfScans source(8);
  client::UploadOptions options;
  const client::UploadResult uploaded =
      client::ScanUploader(robot, {kOwnMap, kRobot, "r1.day"}, options).Run(source);
  EXPECT_EQ(uploaded.status.code(), absl::StatusCode::kResourceExhausted) << uploaded.status;
  EXPECT_NE(uploaded.status.message().find(absl::StrCat(
                "payload bytes in the last 24 h of its ", limit,
                " a day (max_ingest_bytes_per_day_per_token); this scan's ", scan_bytes, " bytes")),
            std::string::npos)
      << uploaded.status;
  EXPECT_NE(uploaded.status.message().find("(not retried: "), std::string::npos) << uploaded.status;
  EXPECT_EQ(uploaded.summary.acked, 3u);
  EXPECT_EQ(uploaded.summary.bytes_acked, 3 * scan_bytes);
  EXPECT_EQ(uploaded.summary.retries, 0u);
  EXPECT_EQ(uploaded.failed_seq, 4u);
  auto state = admin.GetSessionState(kOwnMap, "r1.day");
  ASSERT_TRUE(state.ok()) << state.status();
  EXPECT_EQ(state->scan_count, 3u);
  EXPECT_EQ(state->last_seq, 3u);

  auto ingest = v1::Ingest::NewStub(
      grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  const RawUpload raw = UploadRaw(ingest.get(), robot_.token, "r1.day2", 1);
  EXPECT_EQ(raw.status.error_code(), StatusCode::RESOURCE_EXHAUSTED) << raw.status.error_message();
  EXPECT_EQ(raw.received, 0u);
  ASSERT_FALSE(raw.hint.empty());
  EXPECT_GT(std::stoll(raw.hint), 23LL * 3'600'000);
  EXPECT_LE(std::stoll(raw.hint), 24LL * 3'600'000);
  EXPECT_FALSE(admin.GetSessionState(kOwnMap, "r1.day2")->exists);
  // The admin's token has its own day.
  EXPECT_TRUE(UploadRaw(ingest.get(), kAdminToken, "r1.admin", 3).status.ok());
  EXPECT_GE(QuotaRefusals(*admin_channel_, "max_ingest_bytes_per_day_per_token"), 2);
  EXPECT_EQ(server_->Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
