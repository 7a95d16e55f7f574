// MapStore contract, every backend: access tokens and the bounded audit trail (SQLite schema v5).
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "storage/contract/store_harness.h"

namespace hybridmap::storage {
namespace {

AccessTokenRecord Token(const std::string& id, const std::string& role = "robot") {
  AccessTokenRecord t;
  t.token_id = id;
  t.secret_sha256 = std::string(32, '\x5a');
  t.role = role;
  t.robot_id = "r1";
  t.maps = {"lab", "depot"};
  t.created_by = "bootstrap";
  t.created_ns = 100;
  t.expires_ns = 5000;
  return t;
}

class AccessStoreTest : public testing::StoreContractTest {
 protected:
};

TEST_P(AccessStoreTest, ATokenRoundTripsWithItsScope) {
  ASSERT_TRUE(store_->CreateAccessToken(Token("t1")).ok());
  auto got = store_->GetAccessToken("t1");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->secret_sha256, std::string(32, '\x5a'));
  EXPECT_EQ(got->role, "robot");
  EXPECT_EQ(got->robot_id, "r1");
  EXPECT_EQ(got->maps, (std::vector<std::string>{"lab", "depot"}));
  EXPECT_EQ(got->created_by, "bootstrap");
  EXPECT_EQ(got->created_ns, 100);
  EXPECT_EQ(got->expires_ns, 5000);
  EXPECT_EQ(got->revoked_ns, 0);
  EXPECT_EQ(got->last_used_ns, 0);

  EXPECT_EQ(store_->CreateAccessToken(Token("t1")).code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(store_->GetAccessToken("nope").status().code(), absl::StatusCode::kNotFound);
}

TEST_P(AccessStoreTest, BadTokensAreRefused) {
  AccessTokenRecord bad_hash = Token("a");
  bad_hash.secret_sha256 = "short";
  EXPECT_EQ(store_->CreateAccessToken(bad_hash).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(store_->CreateAccessToken(Token("b", "root")).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(store_->CreateAccessToken(Token("")).code(), absl::StatusCode::kInvalidArgument);
  AccessTokenRecord bad_map = Token("c");
  bad_map.maps = {"a,b"};
  EXPECT_EQ(store_->CreateAccessToken(bad_map).code(), absl::StatusCode::kInvalidArgument);
  auto all = store_->ListAccessTokens();
  ASSERT_TRUE(all.ok());
  EXPECT_TRUE(all->empty());
}

TEST_P(AccessStoreTest, RevokeKeepsTheFirstTimeAndTouchOnlyMovesForward) {
  ASSERT_TRUE(store_->CreateAccessToken(Token("t1")).ok());
  AccessTokenRecord every_map = Token("t2", "operator");
  every_map.maps.clear();
  every_map.created_ns = 200;
  ASSERT_TRUE(store_->CreateAccessToken(every_map).ok());

  ASSERT_TRUE(store_->RevokeAccessToken("t1", 700).ok());
  ASSERT_TRUE(store_->RevokeAccessToken("t1", 900).ok());
  EXPECT_EQ(store_->RevokeAccessToken("nope", 1).code(), absl::StatusCode::kNotFound);
  ASSERT_TRUE(store_->TouchAccessToken("t2", 50).ok());
  ASSERT_TRUE(store_->TouchAccessToken("t2", 40).ok());
  EXPECT_EQ(store_->TouchAccessToken("nope", 1).code(), absl::StatusCode::kNotFound);

  auto all = store_->ListAccessTokens();
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 2u);
  EXPECT_EQ((*all)[0].token_id, "t1");
  EXPECT_EQ((*all)[0].revoked_ns, 700);
  EXPECT_EQ((*all)[1].token_id, "t2");
  EXPECT_TRUE((*all)[1].maps.empty());
  EXPECT_EQ((*all)[1].last_used_ns, 50);
  EXPECT_EQ((*all)[1].revoked_ns, 0);
}

// Row i of a test's audit trail: at i * 10 ns, by "t<i>", about map lab.
AuditRecord AuditRow(int i, const std::string& method, int code, const std::string& message) {
  AuditRecord r;
  r.at_ns = i * 10;
  r.principal = "t" + std::to_string(i);
  r.method = method;
  r.target = "lab";
  r.peer = "ipv4:127.0.0.1:1";
  r.code = code;
  r.message = message;
  return r;
}

TEST_P(AccessStoreTest, TheAuditTrailIsBoundedAndFiltersByTime) {
  for (int i = 1; i <= 10; ++i) {
    ASSERT_TRUE(
        store_->AppendAudit(AuditRow(i, "/hybridmap.v1.Admin/CreateMap", 7, "no"), /*keep_rows=*/4)
            .ok());
  }
  auto rows = store_->ListAudit(0, 100);
  ASSERT_TRUE(rows.ok()) << rows.status();
  ASSERT_EQ(rows->size(), 4u);  // the oldest 6 dropped
  EXPECT_EQ(rows->front().principal, "t7");
  EXPECT_EQ(rows->back().principal, "t10");
  EXPECT_EQ(rows->back().code, 7);
  EXPECT_EQ(rows->back().peer, "ipv4:127.0.0.1:1");

  auto since = store_->ListAudit(90, 100);
  ASSERT_TRUE(since.ok());
  ASSERT_EQ(since->size(), 2u);
  EXPECT_EQ(since->front().at_ns, 90);
  auto newest = store_->ListAudit(0, 1);
  ASSERT_TRUE(newest.ok());
  ASSERT_EQ(newest->size(), 1u);
  EXPECT_EQ(newest->front().principal, "t10");
  EXPECT_EQ(store_->AppendAudit(AuditRecord{}, 0).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// An admin action's row is appended before the action (its id returned once committed) and
// given the action's outcome afterwards; only that row changes. A row dropped beyond keep_rows,
// or no row at all, is NOT_FOUND.
TEST_P(AccessStoreTest, AnAuditRowGetsItsOutcomeByIdAndOnlyThatRowChanges) {
  std::vector<int64_t> ids;
  for (int i = 1; i <= 3; ++i) {
    absl::StatusOr<int64_t> id =
        store_->AppendAudit(AuditRow(i, "/hybridmap.v1.Admin/CompactMap", 2, "begun"),
                            /*keep_rows=*/3);
    ASSERT_TRUE(id.ok()) << id.status();
    if (!ids.empty()) {
      EXPECT_GT(*id, ids.back());
    }
    ids.push_back(*id);
  }
  ASSERT_TRUE(store_->SetAuditOutcome(ids[1], "lab/done", 0, "").ok());
  auto rows = store_->ListAudit(0, 100);
  ASSERT_TRUE(rows.ok()) << rows.status();
  ASSERT_EQ(rows->size(), 3u);
  for (size_t i = 0; i < rows->size(); ++i) {
    EXPECT_EQ((*rows)[i].id, ids[i]);
    EXPECT_EQ((*rows)[i].principal, "t" + std::to_string(i + 1));
    EXPECT_EQ((*rows)[i].at_ns, static_cast<int64_t>(i + 1) * 10);
    EXPECT_EQ((*rows)[i].target, i == 1 ? "lab/done" : "lab");
    EXPECT_EQ((*rows)[i].code, i == 1 ? 0 : 2);
    EXPECT_EQ((*rows)[i].message, i == 1 ? "" : "begun");
  }
  AuditRecord fourth;
  fourth.method = "/hybridmap.v1.Admin/CreateMap";
  ASSERT_TRUE(store_->AppendAudit(fourth, /*keep_rows=*/3).ok());  // drops ids[0]
  EXPECT_EQ(store_->SetAuditOutcome(ids[0], "x", 0, "").code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->SetAuditOutcome(ids.back() + 1000, "x", 0, "").code(),
            absl::StatusCode::kNotFound);
}

INSTANTIATE_STORE_CONTRACT(AccessStoreTest);

}  // namespace
}  // namespace hybridmap::storage
