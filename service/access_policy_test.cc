// The role table, the token format and the start-up security decisions, without a server (the role
// matrix through a real hybridmapd is tests/e2e/access_e2e_test.cc).
#include "service/access_policy.h"

#include <gtest/gtest.h>

#include <set>
#include <string>

#include "hybridmap/v1/access.grpc.pb.h"
#include "hybridmap/v1/admin.grpc.pb.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "service/access_token.h"
#include "service/server_security.h"

namespace hybridmap::service {
namespace {

const MethodRule& Rule(const std::string& method) {
  const MethodRule* rule = FindMethodRule(method);
  EXPECT_NE(rule, nullptr) << method;
  static const MethodRule kNone{};
  return rule != nullptr ? *rule : kNone;
}

TEST(AccessPolicyTest, EveryMethodOfTheApiHasExactlyOneRule) {
  std::set<std::string> in_api;
  // The generated services (their headers above link them into the descriptor pool).
  v1::Admin::Service admin;
  v1::Ingest::Service ingest;
  v1::Query::Service query;
  v1::Access::Service access;
  for (const char* name :
       {"hybridmap.v1.Admin", "hybridmap.v1.Ingest", "hybridmap.v1.Query", "hybridmap.v1.Access"}) {
    const google::protobuf::ServiceDescriptor* service =
        google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(name);
    ASSERT_NE(service, nullptr) << name;
    for (int i = 0; i < service->method_count(); ++i) {
      in_api.insert("/" + service->full_name() + "/" + service->method(i)->name());
    }
  }
  std::set<std::string> in_table;
  for (const MethodRule& rule : MethodRules()) {
    EXPECT_TRUE(in_table.insert(std::string(rule.method)).second) << rule.method << " twice";
  }
  for (const std::string& method : in_api) EXPECT_EQ(in_table.count(method), 1u) << method;
  // Besides the API, only reflection; health checking needs no token.
  EXPECT_EQ(in_table.size(), in_api.size() + 1);
  EXPECT_EQ(FindMethodRule("/grpc.health.v1.Health/Check"), nullptr);
}

TEST(AccessPolicyTest, RolesAndScopes) {
  const Principal robot{"t1", Role::kRobot, "r1", {"lab", "depot"}};
  const Principal op{"t2", Role::kOperator, "", {"lab"}};
  const Principal admin{"t3", Role::kAdmin, "", {}};
  const MethodRule& ingest = Rule("/hybridmap.v1.Ingest/StreamScans");
  EXPECT_TRUE(Authorize(robot, ingest, "lab", "r1").ok());
  EXPECT_TRUE(Authorize(robot, ingest, "depot", "r1").ok());
  EXPECT_EQ(Authorize(robot, ingest, "lab", "r2").code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(Authorize(robot, ingest, "office", "r1").code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(Authorize(op, ingest, "lab", "r1").code(), absl::StatusCode::kPermissionDenied);
  EXPECT_TRUE(Authorize(admin, ingest, "office", "any").ok());

  const MethodRule& tiles = Rule("/hybridmap.v1.Query/GetTiles");
  EXPECT_TRUE(Authorize(op, tiles, "lab", "").ok());
  EXPECT_EQ(Authorize(op, tiles, "depot", "").code(), absl::StatusCode::kPermissionDenied);
  EXPECT_TRUE(Authorize(robot, tiles, "depot", "").ok());

  const MethodRule& model = Rule("/hybridmap.v1.Admin/UploadModel");
  EXPECT_TRUE(Authorize(op, model, "lab", "").ok());
  EXPECT_EQ(Authorize(robot, model, "lab", "").code(), absl::StatusCode::kPermissionDenied);
  for (const char* admin_only :
       {"/hybridmap.v1.Admin/CreateMap", "/hybridmap.v1.Admin/CompactMap",
        "/hybridmap.v1.Admin/RebuildHybrid", "/hybridmap.v1.Access/CreateToken",
        "/hybridmap.v1.Access/ListAudit"}) {
    EXPECT_EQ(Authorize(op, Rule(admin_only), "lab", "").code(),
              absl::StatusCode::kPermissionDenied)
        << admin_only;
    EXPECT_TRUE(Authorize(admin, Rule(admin_only), "lab", "").ok()) << admin_only;
    EXPECT_TRUE(Rule(admin_only).roles == static_cast<uint8_t>(Role::kAdmin)) << admin_only;
  }
  const absl::Status denied = Authorize(robot, ingest, "lab", "r2");
  EXPECT_NE(denied.message().find("may not upload as \"r2\""), absl::string_view::npos) << denied;
}

TEST(AccessTokenTest, MadeTokensSplitAndHashToWhatIsStored) {
  absl::StatusOr<NewToken> a = MakeToken();
  absl::StatusOr<NewToken> b = MakeToken();
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NE(a->token, b->token);
  std::string id, secret;
  ASSERT_TRUE(SplitToken(a->token, &id, &secret));
  EXPECT_EQ(id, a->token_id);
  EXPECT_EQ(id.size(), 16u);
  EXPECT_EQ(secret.size(), 64u);
  EXPECT_TRUE(SameDigest(Sha256(secret), a->secret_sha256));
  EXPECT_FALSE(SameDigest(Sha256(secret), b->secret_sha256));
  EXPECT_EQ(a->token.find(secret), a->token.size() - secret.size());
  EXPECT_FALSE(SplitToken("hm_" + id, &id, &secret));
  EXPECT_FALSE(SplitToken("hm_XYZ_" + std::string(64, 'a'), &id, &secret));
  EXPECT_FALSE(SameDigest("short", "short"));
  // SHA-256 of "abc" (FIPS 180-2 test vector).
  EXPECT_EQ(Sha256("abc").substr(0, 4), std::string("\xba\x78\x16\xbf", 4));
}

TEST(AccessTokenTest, BearerHeaders) {
  EXPECT_EQ(BearerToken("Bearer abc"), "abc");
  EXPECT_EQ(BearerToken("bearer  abc "), "abc");
  EXPECT_EQ(BearerToken("Basic abc"), "");
  EXPECT_EQ(BearerToken("Bearer "), "");
  EXPECT_EQ(BearerToken("abc"), "");
}

TEST(ServerSecurityTest, LoopbackAndExposure) {
  EXPECT_TRUE(IsLoopbackListen("127.0.0.1:50051"));
  EXPECT_TRUE(IsLoopbackListen("127.1.2.3:0"));
  EXPECT_TRUE(IsLoopbackListen("localhost:1"));
  EXPECT_TRUE(IsLoopbackListen("[::1]:1"));
  EXPECT_FALSE(IsLoopbackListen("0.0.0.0:50051"));
  EXPECT_FALSE(IsLoopbackListen("[::]:50051"));
  EXPECT_FALSE(IsLoopbackListen(":50051"));
  EXPECT_FALSE(IsLoopbackListen("10.0.0.5:50051"));
  EXPECT_FALSE(IsLoopbackListen("127.example.org:1"));

  DaemonOptions o;
  o.listen = "0.0.0.0:50051";
  EXPECT_EQ(CheckExposure(o, /*auth_enabled=*/true).code(), absl::StatusCode::kFailedPrecondition);
  o.tls_cert = "s.pem";
  o.tls_key = "s.key";
  EXPECT_EQ(CheckExposure(o, false).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(CheckExposure(o, true).ok());
  o.tls_cert.clear();
  o.insecure = true;
  EXPECT_TRUE(CheckExposure(o, false).ok());
  o.listen = "127.0.0.1:1";
  o.insecure = false;
  EXPECT_TRUE(CheckExposure(o, false).ok());
}

TEST(ServerSecurityTest, TheAdminTokenComesFromTheFileElseTheEnvironment) {
  DaemonOptions o;
  EXPECT_EQ(*ReadAdminToken(o, nullptr), "");
  EXPECT_EQ(*ReadAdminToken(o, "  0123456789abcdef0123\n"), "0123456789abcdef0123");
  EXPECT_EQ(ReadAdminToken(o, "short").status().code(), absl::StatusCode::kInvalidArgument);
  o.admin_token_file = "/nonexistent/admin-token";
  const auto missing = ReadAdminToken(o, "0123456789abcdef0123");
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(missing.status().message().find("/nonexistent/admin-token"), std::string::npos);
}

}  // namespace
}  // namespace hybridmap::service
