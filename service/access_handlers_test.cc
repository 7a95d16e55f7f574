// The Access group in-process: AccessService behind AccessControl on a grpc::Server with no
// listening port, called through its in-process channel by the real client library
// (client::AccessClient; the caller's `authorization` metadata added by a client interceptor, as
// client::CreateChannel does), over a real SQLite file reached through
// storage::testing::FaultyMapStore (a store that can be told to fail). Tokens are written straight
// into the store, so no call of the test depends on another. What must hold: each token call
// answers each caller its exact code and reason, a refused call stores nothing and leaves one
// audit row naming who was refused, the calls' own checks name the field, a revocation holds from
// the next call, and a store failure is the store's code (retry), never a bad token.
// tests/e2e/access_e2e_test.cc runs the role matrix of every RPC through the real hybridmapd;
// service/access_policy_test.cc checks the role table without a server.
#include <grpcpp/grpcpp.h>
#include <grpcpp/support/client_interceptor.h>
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "client/access_client.h"
#include "client/client.h"
#include "engine/service_context.h"
#include "gmock/gmock.h"
#include "service/access_control.h"
#include "service/access_service.h"
#include "service/access_token.h"
#include "service/admin_service.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/testing/faulty_map_store.h"
#include "storage/testing/scan_records.h"
#include "storage/testing/test_util.h"

namespace hybridmap::service {
namespace {

using ::testing::HasSubstr;

constexpr char kBootstrapToken[] = "in-process-admin-token-0123456789abcdef";
constexpr int64_t kHourNs = 3600LL * 1'000'000'000;

// Adds these `authorization` values to every call (none: a call without a token).
class AuthorizationInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit AuthorizationInterceptor(const std::vector<std::string>* values) : values_(*values) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(
            grpc::experimental::InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      for (const std::string& value : values_) {
        methods->GetSendInitialMetadata()->insert({"authorization", value});
      }
    }
    methods->Proceed();
  }

 private:
  const std::vector<std::string>& values_;
};

class AuthorizationFactory final : public grpc::experimental::ClientInterceptorFactoryInterface {
 public:
  explicit AuthorizationFactory(std::vector<std::string> values) : values_(std::move(values)) {}
  grpc::experimental::Interceptor* CreateClientInterceptor(
      grpc::experimental::ClientRpcInfo* /*info*/) override {
    return new AuthorizationInterceptor(&values_);
  }

 private:
  const std::vector<std::string> values_;
};

std::string Bearer(const std::string& token) { return "Bearer " + token; }

// The callers of the matrix: every way to be refused, then the two admins.
enum Caller {
  kNone,
  kTwoHeaders,
  kNotBearer,
  kUnknown,
  kWrongSecret,
  kExpired,
  kRevoked,
  kRobot,
  kOperator,
  kAdmin,
  kBootstrap,
  kCallers
};
constexpr Caller kRefused[] = {kNone,    kTwoHeaders, kNotBearer, kUnknown, kWrongSecret,
                               kExpired, kRevoked,    kRobot,     kOperator};
const char* const kCallerNames[] = {"none",         "two headers", "not bearer", "unknown",
                                    "wrong secret", "expired",     "revoked",    "robot",
                                    "operator",     "admin",       "bootstrap"};

constexpr char kCreateToken[] = "/hybridmap.v1.Access/CreateToken";
constexpr char kListTokens[] = "/hybridmap.v1.Access/ListTokens";
constexpr char kRevokeToken[] = "/hybridmap.v1.Access/RevokeToken";
constexpr char kListAudit[] = "/hybridmap.v1.Access/ListAudit";
constexpr const char* kMethods[] = {kCreateToken, kListTokens, kRevokeToken, kListAudit};

class AccessHandlersTest : public ::testing::Test {
 protected:
  void SetUp() override {
    storage::SqliteOptions sqlite;
    sqlite.path = dir_.File("map.sqlite");
    sqlite.synchronous_full = false;
    storage::SqliteBackend backend(sqlite);
    auto store = backend.OpenWriter();
    ASSERT_TRUE(store.ok()) << store.status();
    store_ = std::make_unique<storage::testing::FaultyMapStore>(std::move(*store), plan_);
    auto inspect = backend.OpenWriter();  // what is stored, past the gate's cache and the faults
    ASSERT_TRUE(inspect.ok()) << inspect.status();
    inspect_ = std::move(*inspect);

    AccessOptions options;
    options.enabled = true;
    options.bootstrap_sha256 = Sha256(kBootstrapToken);
    options.audit_refusals_per_second = 1'000'000;  // every refusal recorded
    access_ = std::make_unique<AccessControl>(store_.get(), options);
    service_ = std::make_unique<AccessService>(access_.get());
    // The Admin group over the same gated store (its admin actions go through the audit too).
    context_.writer = context_.reader = store_.get();
    admin_service_ = std::make_unique<AdminService>(&context_, access_.get(), dir_.File("backups"));
    grpc::ServerBuilder builder;  // no listening port: in-process channels only
    builder.RegisterService(service_.get());
    builder.RegisterService(admin_service_.get());
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);

    robot_ = Stored("robot", "r1", {"lab"});
    operator_ = Stored("operator", "", {"lab"});
    admin_ = Stored("admin", "", {});
    expired_ = Stored("admin", "", {}, WallClockNs() - kHourNs);
    revoked_ = Stored("admin", "", {});
    ASSERT_TRUE(inspect_->RevokeAccessToken(revoked_.token_id, WallClockNs()).ok());
    victim_ = Stored("operator", "", {});
  }

  void TearDown() override {
    if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now());
    server_.reset();
    service_.reset();
    admin_service_.reset();
    access_.reset();
    store_.reset();
    inspect_.reset();
  }

  // A token written straight into the store, made by "test".
  NewToken Stored(const std::string& role, const std::string& robot,
                  const std::vector<std::string>& maps, int64_t expires_ns = 0) {
    absl::StatusOr<NewToken> token = MakeToken();
    EXPECT_TRUE(token.ok()) << token.status();
    storage::AccessTokenRecord record;
    record.token_id = token->token_id;
    record.secret_sha256 = token->secret_sha256;
    record.role = role;
    record.robot_id = robot;
    record.maps = maps;
    record.created_by = "test";
    record.created_ns = WallClockNs() - 2 * kHourNs;
    record.expires_ns = expires_ns;
    EXPECT_TRUE(inspect_->CreateAccessToken(record).ok());
    return token.value_or(NewToken{});
  }

  // An in-process channel whose calls carry `values` (their `authorization` metadata).
  std::shared_ptr<grpc::Channel> ChannelAs(std::vector<std::string> values) {
    std::vector<std::unique_ptr<grpc::experimental::ClientInterceptorFactoryInterface>> creators;
    creators.push_back(std::make_unique<AuthorizationFactory>(std::move(values)));
    return server_->experimental().InProcessChannelWithInterceptors(grpc::ChannelArguments(),
                                                                    std::move(creators));
  }
  // The client library as `values`.
  client::AccessClient As(std::vector<std::string> values) {
    return client::AccessClient(ChannelAs(std::move(values)));
  }
  client::AccessClient As(Caller caller) { return As(Headers(caller)); }
  client::AccessClient AsBootstrap() { return As(kBootstrap); }

  std::vector<std::string> Headers(Caller caller) const {
    switch (caller) {
      case kNone:
        return {};
      case kTwoHeaders:
        return {Bearer(kBootstrapToken), Bearer(kBootstrapToken)};
      case kNotBearer:
        return {"Basic " + admin_.token};
      case kUnknown:
        return {Bearer("hm_0123456789abcdef_" + std::string(64, 'a'))};
      case kWrongSecret:
        return {Bearer("hm_" + admin_.token_id + "_" + std::string(64, 'b'))};
      case kExpired:
        return {Bearer(expired_.token)};
      case kRevoked:
        return {Bearer(revoked_.token)};
      case kRobot:
        return {Bearer(robot_.token)};
      case kOperator:
        return {Bearer(operator_.token)};
      case kAdmin:
        return {Bearer(admin_.token)};
      default:
        return {Bearer(kBootstrapToken)};
    }
  }

  // A refused caller's code, what its message says, and the principal its audit row names.
  struct Refusal {
    absl::StatusCode code;
    std::string says;
    std::string principal;
  };
  Refusal RefusalOf(Caller caller, const std::string& method) const {
    const absl::StatusCode unauthenticated = absl::StatusCode::kUnauthenticated;
    switch (caller) {
      case kNone:
        return {unauthenticated, "this server requires a token", ""};
      case kTwoHeaders:
        return {unauthenticated, "more than one authorization header", ""};
      case kNotBearer:
        return {unauthenticated, "is not `Bearer <token>`", ""};
      case kUnknown:
      case kWrongSecret:  // the same answer as an unknown id: nothing to learn from it
        return {unauthenticated, "the token is not known to this server", ""};
      case kExpired:  // its secret matched: the audit names it
        return {unauthenticated, "token " + expired_.token_id + " has expired", expired_.token_id};
      case kRevoked:
        return {unauthenticated, "token " + revoked_.token_id + " was revoked", revoked_.token_id};
      case kRobot:
        return {absl::StatusCode::kPermissionDenied, "has role robot; " + method + " needs admin",
                robot_.token_id};
      default:
        return {absl::StatusCode::kPermissionDenied,
                "has role operator; " + method + " needs admin", operator_.token_id};
    }
  }

  // The four calls as `caller` (RevokeToken of victim_): their statuses, in kMethods order.
  std::vector<absl::Status> CallEach(Caller caller) {
    client::AccessClient access = As(caller);
    return {access.CreateToken({"operator", "", {"lab"}, 0}).status(), access.ListTokens().status(),
            access.RevokeToken(victim_.token_id).status(), access.ListAudit(0, 0).status()};
  }

  std::vector<storage::AccessTokenRecord> StoredTokens() const {
    auto tokens = inspect_->ListAccessTokens();
    EXPECT_TRUE(tokens.ok()) << tokens.status();
    return tokens.value_or(std::vector<storage::AccessTokenRecord>{});
  }
  std::vector<storage::AuditRecord> Audit() const {
    auto rows = inspect_->ListAudit(0, 100'000);
    EXPECT_TRUE(rows.ok()) << rows.status();
    return rows.value_or(std::vector<storage::AuditRecord>{});
  }
  storage::AccessTokenRecord StoredToken(const std::string& id) const {
    auto token = inspect_->GetAccessToken(id);
    EXPECT_TRUE(token.ok()) << token.status();
    return token.value_or(storage::AccessTokenRecord{});
  }

  storage::testing::TempDir dir_;
  std::shared_ptr<storage::testing::FaultPlan> plan_ =
      std::make_shared<storage::testing::FaultPlan>();
  std::unique_ptr<storage::MapStore> store_;    // the gate's, through the plan
  std::unique_ptr<storage::MapStore> inspect_;  // the test's own connection
  std::unique_ptr<AccessControl> access_;
  std::unique_ptr<AccessService> service_;
  engine::ServiceContext context_;
  std::unique_ptr<AdminService> admin_service_;
  std::unique_ptr<grpc::Server> server_;
  NewToken robot_, operator_, admin_, expired_, revoked_, victim_;
};

TEST_F(AccessHandlersTest, TheTokenCallsAnswerEachCallerItsCodeAndARefusedCallStoresNothing) {
  const size_t tokens_before = StoredTokens().size();
  using Row = std::tuple<std::string, std::string, int>;  // principal, method, code
  std::multiset<Row> refused;
  for (const Caller caller : kRefused) {
    const std::vector<absl::Status> got = CallEach(caller);
    for (size_t m = 0; m < got.size(); ++m) {
      const Refusal expected = RefusalOf(caller, kMethods[m]);
      EXPECT_EQ(got[m].code(), expected.code) << kMethods[m] << " as " << kCallerNames[caller];
      EXPECT_THAT(std::string(got[m].message()), HasSubstr(expected.says))
          << kMethods[m] << " as " << kCallerNames[caller];
      refused.emplace(expected.principal, kMethods[m], static_cast<int>(expected.code));
    }
  }
  // Nothing stored: no write reached the store, no token made, the victim not revoked; one
  // audit row per refusal.
  EXPECT_EQ(plan_->calls("CreateAccessToken"), 0);
  EXPECT_EQ(plan_->calls("RevokeAccessToken"), 0);
  EXPECT_EQ(StoredTokens().size(), tokens_before);
  EXPECT_EQ(StoredToken(victim_.token_id).revoked_ns, 0);
  std::multiset<Row> audited;
  for (const storage::AuditRecord& row : Audit())
    audited.emplace(row.principal, row.method, row.code);
  EXPECT_EQ(audited, refused);

  // The admins: every call done (the second revocation of the victim keeps the first time).
  for (const Caller caller : {kAdmin, kBootstrap}) {
    for (const absl::Status& s : CallEach(caller)) EXPECT_TRUE(s.ok()) << kCallerNames[caller] << s;
  }
  EXPECT_EQ(StoredTokens().size(), tokens_before + 2);
  EXPECT_GT(StoredToken(victim_.token_id).revoked_ns, 0);
}

// CreateToken's own checks (access.proto), each naming what is wrong, audited with the request's
// role and robot id as target; a refused request stores no token. A made token is usable at once
// with its role, its creator and its lifetime.
TEST_F(AccessHandlersTest, CreateTokenRefusesBadScopesNamingTheFieldAndMakesUsableTokens) {
  const size_t tokens_before = StoredTokens().size();
  const std::vector<std::pair<client::TokenRequest, std::string>> bad = {
      {{"root", "", {}, 0}, "role \"root\" is not one of robot, operator, admin"},
      {{"robot", "", {"lab"}, 0}, "robot_id"},
      {{"robot", "r1", {}, 0}, "a robot token needs its maps (maps is empty)"},
      {{"robot", "r1", {"lab", "no spaces"}, 0}, "maps[1]"},
      {{"operator", "r1", {"lab"}, 0}, "robot_id is only for robot tokens, not operator"},
      {{"admin", "", {"lab"}, 0}, "an admin token covers every map; maps must be empty"},
      {{"operator", "", {}, -1}, "expires_in_s -1 is outside 0.."},
      {{"operator", "", {}, 11LL * 366 * 24 * 3600}, "expires_in_s"},
  };
  client::AccessClient bootstrap = AsBootstrap();
  for (const auto& [request, says] : bad) {
    const absl::Status refused = bootstrap.CreateToken(request).status();
    EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument) << says << ": " << refused;
    EXPECT_THAT(std::string(refused.message()), HasSubstr(says));
  }
  EXPECT_EQ(StoredTokens().size(), tokens_before);
  const std::vector<storage::AuditRecord> audit = Audit();
  ASSERT_EQ(audit.size(), bad.size());
  for (size_t i = 0; i < bad.size(); ++i) {
    EXPECT_EQ(audit[i].principal, kBootstrapPrincipal);
    EXPECT_EQ(audit[i].method, kCreateToken);
    EXPECT_EQ(audit[i].target, bad[i].first.role + ":" + bad[i].first.robot_id);
    EXPECT_EQ(audit[i].code, static_cast<int>(absl::StatusCode::kInvalidArgument));
  }

  absl::StatusOr<client::NewToken> made = bootstrap.CreateToken({"robot", "r7", {"lab"}, 3600});
  ASSERT_TRUE(made.ok()) << made.status();
  EXPECT_EQ(made->info.role, "robot");
  EXPECT_EQ(made->info.robot_id, "r7");
  EXPECT_EQ(made->info.created_by, kBootstrapPrincipal);
  EXPECT_EQ(made->info.expires_ns, made->info.created_ns + 3600 * 1'000'000'000LL);
  const storage::AccessTokenRecord stored = StoredToken(made->info.token_id);
  EXPECT_EQ(stored.maps, std::vector<std::string>{"lab"});
  EXPECT_EQ(stored.secret_sha256.size(), 32u);
  EXPECT_TRUE(
      SameDigest(Sha256(made->token.substr(made->token.rfind('_') + 1)), stored.secret_sha256))
      << "the store keeps the hash of the token's secret";
  // Its first call: known at once, refused only by its role.
  const absl::Status as_robot = As({Bearer(made->token)}).ListTokens().status();
  EXPECT_EQ(as_robot.code(), absl::StatusCode::kPermissionDenied) << as_robot;
  EXPECT_THAT(std::string(as_robot.message()), HasSubstr(made->info.token_id + " has role robot"));
  // An admin token it made makes tokens in turn, as their creator.
  absl::StatusOr<client::NewToken> admin = bootstrap.CreateToken({"admin", "", {}, 0});
  ASSERT_TRUE(admin.ok()) << admin.status();
  absl::StatusOr<client::NewToken> by_admin =
      As({Bearer(admin->token)}).CreateToken({"operator", "", {}, 0});
  ASSERT_TRUE(by_admin.ok()) << by_admin.status();
  EXPECT_EQ(by_admin->info.created_by, admin->info.token_id);
}

// A revocation holds from the token's next call, although the gate had the token in memory;
// revoking again keeps the first time; an unknown id is NOT_FOUND, audited.
TEST_F(AccessHandlersTest, ARevocationHoldsFromTheNextCallAndKeepsItsFirstTime) {
  client::AccessClient as_admin = As(kAdmin);
  ASSERT_TRUE(as_admin.ListTokens().ok());  // the gate now knows the token
  client::AccessClient bootstrap = AsBootstrap();
  absl::StatusOr<client::TokenInfo> revoked = bootstrap.RevokeToken(admin_.token_id);
  ASSERT_TRUE(revoked.ok()) << revoked.status();
  EXPECT_GT(revoked->revoked_ns, 0);
  const absl::Status refused = as_admin.ListTokens().status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kUnauthenticated) << refused;
  EXPECT_THAT(std::string(refused.message()), HasSubstr(admin_.token_id + " was revoked"));
  absl::StatusOr<client::TokenInfo> again = bootstrap.RevokeToken(admin_.token_id);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->revoked_ns, revoked->revoked_ns);

  const absl::Status unknown = bootstrap.RevokeToken("ffffffffffffffff").status();
  EXPECT_EQ(unknown.code(), absl::StatusCode::kNotFound) << unknown;
  const std::vector<storage::AuditRecord> audit = Audit();
  ASSERT_FALSE(audit.empty());
  EXPECT_EQ(audit.back().method, kRevokeToken);
  EXPECT_EQ(audit.back().target, "ffffffffffffffff");
  EXPECT_EQ(audit.back().code, static_cast<int>(absl::StatusCode::kNotFound));
}

// ListAudit: the newest max_rows rows oldest first, rows from since_ns on, max_rows bounded.
TEST_F(AccessHandlersTest, ListAuditGivesTheNewestRowsOldestFirstWithinItsBound) {
  client::AccessClient bootstrap = AsBootstrap();
  std::vector<std::string> made;
  for (int i = 0; i < 5; ++i) {
    absl::StatusOr<client::NewToken> token = bootstrap.CreateToken({"operator", "", {}, 0});
    ASSERT_TRUE(token.ok()) << token.status();
    made.push_back(token->info.token_id);
  }
  absl::StatusOr<std::vector<client::AuditEntry>> all = bootstrap.ListAudit(0, 0);
  ASSERT_TRUE(all.ok()) << all.status();
  ASSERT_EQ(all->size(), made.size());
  for (size_t i = 0; i < made.size(); ++i) EXPECT_EQ((*all)[i].target, made[i]);
  absl::StatusOr<std::vector<client::AuditEntry>> newest = bootstrap.ListAudit(0, 2);
  ASSERT_TRUE(newest.ok()) << newest.status();
  ASSERT_EQ(newest->size(), 2u);
  EXPECT_EQ((*newest)[0].target, made[3]);
  EXPECT_EQ((*newest)[1].target, made[4]);
  absl::StatusOr<std::vector<client::AuditEntry>> since = bootstrap.ListAudit((*all)[3].at_ns, 0);
  ASSERT_TRUE(since.ok()) << since.status();
  ASSERT_FALSE(since->empty());
  EXPECT_EQ(since->front().at_ns, (*all)[3].at_ns);
  EXPECT_EQ(since->back().target, made[4]);

  EXPECT_TRUE(bootstrap.ListAudit(0, 10'000).ok());
  const absl::Status over = bootstrap.ListAudit(0, 10'001).status();
  EXPECT_EQ(over.code(), absl::StatusCode::kInvalidArgument) << over;
  EXPECT_THAT(std::string(over.message()), HasSubstr("max_rows 10001 is over 10000"));
}

// The store fails: the caller gets the store's code and message (UNAVAILABLE: retry), not
// UNAUTHENTICATED, and nothing is stored; the refused admin action is still audited.
TEST_F(AccessHandlersTest, AStoreFailureIsTheStoresCodeNeverABadToken) {
  const absl::Status busy = absl::UnavailableError("sqlite:map.sqlite: database is locked");
  plan_->FailFrom("GetAccessToken", 1, busy);
  const absl::Status lookup = As(kOperator).ListTokens().status();
  EXPECT_EQ(plan_->failures("GetAccessToken"), 1);
  EXPECT_EQ(lookup.code(), absl::StatusCode::kUnavailable) << lookup;
  EXPECT_THAT(std::string(lookup.message()), HasSubstr(busy.message()));
  plan_->Clear();
  EXPECT_EQ(As(kOperator).ListTokens().status().code(), absl::StatusCode::kPermissionDenied);

  const size_t tokens_before = StoredTokens().size();
  client::AccessClient bootstrap = AsBootstrap();
  plan_->FailFrom("CreateAccessToken", 1, busy);
  absl::StatusOr<client::NewToken> made = bootstrap.CreateToken({"operator", "", {}, 0});
  EXPECT_EQ(made.status().code(), absl::StatusCode::kUnavailable) << made.status();
  EXPECT_EQ(StoredTokens().size(), tokens_before);
  plan_->FailFrom("RevokeAccessToken", 1, busy);
  EXPECT_EQ(bootstrap.RevokeToken(victim_.token_id).status().code(),
            absl::StatusCode::kUnavailable);
  EXPECT_EQ(StoredToken(victim_.token_id).revoked_ns, 0);
  const absl::Status damaged =
      absl::DataLossError("sqlite:map.sqlite: database disk image is malformed");
  plan_->FailFrom("ListAccessTokens", 1, damaged);
  const absl::Status listed = bootstrap.ListTokens().status();
  EXPECT_EQ(listed.code(), absl::StatusCode::kDataLoss) << listed;
  EXPECT_THAT(std::string(listed.message()), HasSubstr(damaged.message()));
  plan_->Clear();

  std::map<std::string, int> codes;  // the admin actions' rows: method → code
  for (const storage::AuditRecord& row : Audit()) {
    if (row.principal == kBootstrapPrincipal) codes[row.method] = row.code;
  }
  const int unavailable = static_cast<int>(absl::StatusCode::kUnavailable);
  EXPECT_EQ(codes,
            (std::map<std::string, int>{{kCreateToken, unavailable}, {kRevokeToken, unavailable}}));
}

// Everything a store holds that an admin action could change: maps, their settings and
// stats, versions, models, tokens and the audit trail, as text.
std::string Everything(storage::MapStore& store) {
  std::string out;
  auto maps = store.ListMaps();
  EXPECT_TRUE(maps.ok()) << maps.status();
  for (const storage::MapRecord& map : maps.value_or(std::vector<storage::MapRecord>{})) {
    auto stats = store.GetMapStats(map.name);
    auto hybrid = store.GetHybridState(map.name);
    auto models = store.ListModels(map.name, /*with_mesh=*/true);
    EXPECT_TRUE(stats.ok() && hybrid.ok() && models.ok()) << map.name;
    out += map.name + " " + map.description + " " + map.settings.registration_method + " " +
           std::to_string(stats.ok() ? stats->scans : 0) + " " +
           std::to_string(stats.ok() ? stats->latest_version : -1) + " " +
           std::to_string(stats.ok() ? stats->oldest_version : -1) + " " +
           std::to_string(hybrid.ok() ? hybrid->rebuild_requested_ns : -1) + "\n";
    for (const storage::ModelRecord& m : models.value_or(std::vector<storage::ModelRecord>{})) {
      out += "  model " + m.model_id + " " + std::to_string(m.mesh.size()) + "\n";
    }
  }
  auto tokens = store.ListAccessTokens();
  EXPECT_TRUE(tokens.ok()) << tokens.status();
  for (const auto& t : tokens.value_or(std::vector<storage::AccessTokenRecord>{})) {
    out += "token " + t.token_id + " " + t.role + " " + std::to_string(t.revoked_ns) + "\n";
  }
  auto audit = store.ListAudit(0, 100'000);
  EXPECT_TRUE(audit.ok()) << audit.status();
  for (const storage::AuditRecord& r : audit.value_or(std::vector<storage::AuditRecord>{})) {
    out += "audit " + std::to_string(r.id) + " " + r.method + " " + r.target + " " +
           std::to_string(r.code) + " " + r.message + "\n";
  }
  return out;
}

// An admin action and its audit row never disagree: when the row cannot be written, the action
// is not done (UNAVAILABLE saying so, nothing stored changes, the store's write never called);
// once the trail answers again the same action is done and its one row has its outcome.
TEST_F(AccessHandlersTest, AnAdminActionWhoseAuditRowCannotBeWrittenIsNotDone) {
  ASSERT_TRUE(inspect_->CreateMap("lab", "the lab").ok());
  const std::string before = Everything(*inspect_);
  const absl::Status locked = absl::UnavailableError("sqlite:map.sqlite: database is locked");
  plan_->FailFrom("AppendAudit", 1, locked);
  client::Client admin(ChannelAs(Headers(kAdmin)));
  client::AccessClient access = As(kBootstrap);
  const std::vector<std::pair<std::string, absl::Status>> refused = {
      {"CreateMap", admin.CreateMap("depot", "").status()},
      {"CompactMap", admin.CompactMap("lab", 0, 1).status()},
      {"RebuildHybrid", admin.RebuildHybrid("lab").status()},
      {"UploadModel", admin.UploadModel("lab", "box", "box", "ply", false).status()},
      {"Backup", access.Backup("copy").status()},
      {"CreateToken", access.CreateToken({"operator", "", {}, 0}).status()},
      {"RevokeToken", access.RevokeToken(victim_.token_id).status()},
  };
  for (const auto& [method, status] : refused) {
    EXPECT_EQ(status.code(), absl::StatusCode::kUnavailable) << method << ": " << status;
    EXPECT_THAT(std::string(status.message()),
                HasSubstr("audit trail cannot be written: " + std::string(locked.message()) +
                          "; the action was not done"))
        << method;
  }
  EXPECT_EQ(plan_->failures("AppendAudit"), static_cast<int>(refused.size()));
  for (const char* write : {"CreateMap", "CompactHistory", "LatestVersion", "RequestHybridRebuild",
                            "PutModel", "BackupTo", "CreateAccessToken", "RevokeAccessToken"}) {
    EXPECT_EQ(plan_->calls(write), 0) << write << " was called although its audit row failed";
  }
  EXPECT_FALSE(std::filesystem::exists(dir_.File("backups/copy")));
  EXPECT_EQ(Everything(*inspect_), before);

  // The trail answers again: the action is done, its one row first written as begun, then given
  // its outcome.
  plan_->Clear();
  ASSERT_TRUE(admin.CreateMap("depot", "").ok());
  EXPECT_TRUE(inspect_->GetMap("depot").ok());
  std::vector<storage::AuditRecord> rows = Audit();
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].method, "/hybridmap.v1.Admin/CreateMap");
  EXPECT_EQ(rows[0].target, "depot");
  EXPECT_EQ(rows[0].principal, admin_.token_id);
  EXPECT_EQ(rows[0].code, 0);
  EXPECT_EQ(rows[0].message, "");

  // The outcome cannot be written: the action is done (it cannot be undone) and its row still
  // says it was begun, with no outcome.
  plan_->FailFrom("SetAuditOutcome", 1, locked);
  ASSERT_TRUE(admin.CreateMap("yard", "").ok());
  EXPECT_EQ(plan_->failures("SetAuditOutcome"), 1);
  rows = Audit();
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].target, "yard");
  EXPECT_EQ(rows[1].code, static_cast<int>(absl::StatusCode::kUnknown));
  EXPECT_EQ(rows[1].message, kActionBegun);
}

// DeleteMap and ListSessions behind the gate: DeleteMap is an admin's; ListSessions an
// operator's (its maps) or an admin's. Each refused caller gets its exact code and reason and
// nothing is deleted; the admin's deletion is done, audited with its outcome, and NOT_FOUND the
// second time.
TEST_F(AccessHandlersTest, DeleteMapAndListSessionsAnswerEachCallerItsCode) {
  constexpr char kDeleteMap[] = "/hybridmap.v1.Admin/DeleteMap";
  constexpr char kListSessions[] = "/hybridmap.v1.Admin/ListSessions";
  for (const char* map : {"lab", "depot"}) {
    ASSERT_TRUE(inspect_->CreateMap(map, "").ok());
    ASSERT_TRUE(
        inspect_->InsertScan(storage::testing::MakeScan(map, "r1", std::string(map) + ".a", 1))
            .ok());
  }
  for (const Caller caller : kRefused) {
    client::AccessClient as = As(caller);
    const absl::Status deleted = as.DeleteMap("lab", true).status();
    const Refusal refusal = RefusalOf(caller, kDeleteMap);
    EXPECT_EQ(deleted.code(), refusal.code) << kCallerNames[caller] << ": " << deleted;
    EXPECT_THAT(std::string(deleted.message()), HasSubstr(refusal.says)) << kCallerNames[caller];
    const absl::Status listed = as.ListSessions("lab").status();
    if (caller == kOperator) {
      EXPECT_TRUE(listed.ok()) << listed;
      continue;
    }
    Refusal list_refusal = RefusalOf(caller, kListSessions);
    if (caller == kRobot) {
      list_refusal.says =
          "has role robot; " + std::string(kListSessions) + " needs operator or admin";
    }
    EXPECT_EQ(listed.code(), list_refusal.code) << kCallerNames[caller] << ": " << listed;
    EXPECT_THAT(std::string(listed.message()), HasSubstr(list_refusal.says))
        << kCallerNames[caller];
  }
  EXPECT_EQ(plan_->calls("DeleteMap"), 0);
  EXPECT_TRUE(inspect_->GetMap("lab").ok());

  // The operator of lab lists lab's sessions, alone among every map; depot is not its.
  client::AccessClient op = As(kOperator);
  absl::StatusOr<std::vector<client::SessionSummary>> mine = op.ListSessions("");
  ASSERT_TRUE(mine.ok()) << mine.status();
  ASSERT_EQ(mine->size(), 1u);
  EXPECT_EQ((*mine)[0].map_id, "lab");
  EXPECT_EQ((*mine)[0].pending, 1u);
  EXPECT_EQ(op.ListSessions("depot").status().code(), absl::StatusCode::kPermissionDenied);

  client::AccessClient admin = As(kAdmin);
  absl::StatusOr<std::vector<client::SessionSummary>> every = admin.ListSessions("");
  ASSERT_TRUE(every.ok()) << every.status();
  EXPECT_EQ(every->size(), 2u);
  // Its scan awaits registration: refused unless forced.
  EXPECT_EQ(admin.DeleteMap("lab", false).status().code(), absl::StatusCode::kFailedPrecondition);
  absl::StatusOr<client::MapDeletion> deleted = admin.DeleteMap("lab", true);
  ASSERT_TRUE(deleted.ok()) << deleted.status();
  EXPECT_EQ(deleted->pending_scans, 1u);
  EXPECT_EQ(deleted->scans, 1u);
  EXPECT_EQ(inspect_->GetMap("lab").status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(inspect_->GetMap("depot").ok());
  EXPECT_EQ(admin.DeleteMap("lab", true).status().code(), absl::StatusCode::kNotFound);
  std::vector<storage::AuditRecord> rows = Audit();
  ASSERT_GE(rows.size(), 3u);
  const int codes[] = {static_cast<int>(absl::StatusCode::kFailedPrecondition), 0,
                       static_cast<int>(absl::StatusCode::kNotFound)};
  for (size_t i = 0; i < 3; ++i) {
    const storage::AuditRecord& row = rows[rows.size() - 3 + i];
    EXPECT_EQ(row.method, kDeleteMap);
    EXPECT_EQ(row.target, "lab");
    EXPECT_EQ(row.principal, admin_.token_id);
    EXPECT_EQ(row.code, codes[i]);
  }
}

// Without authentication (no admin token configured) there is no store of tokens: every token
// call is FAILED_PRECONDITION saying how to turn authentication on.
TEST(AccessHandlersOffTest, WithAuthenticationOffTheTokenCallsSayHowToTurnItOn) {
  AccessService service(&AccessControl::Disabled());
  grpc::ServerBuilder builder;
  builder.RegisterService(&service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  ASSERT_NE(server, nullptr);
  client::AccessClient access(server->InProcessChannel(grpc::ChannelArguments()));
  const std::vector<absl::Status> got = {
      access.CreateToken({"operator", "", {}, 0}).status(), access.ListTokens().status(),
      access.RevokeToken("0123456789abcdef").status(), access.ListAudit(0, 0).status()};
  for (size_t m = 0; m < got.size(); ++m) {
    EXPECT_EQ(got[m].code(), absl::StatusCode::kFailedPrecondition) << kMethods[m] << got[m];
    EXPECT_THAT(std::string(got[m].message()), HasSubstr("--admin-token-file")) << kMethods[m];
  }
  server->Shutdown(std::chrono::system_clock::now());
}

}  // namespace
}  // namespace hybridmap::service
