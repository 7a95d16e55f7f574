#include "storage/sqlite/sqlite.h"

#include <sqlite3.h>

#include <cstdint>
#include <limits>
#include <string>

#include "gtest/gtest.h"
#include "storage/testing/test_util.h"

namespace hybridmap::storage {
namespace {

using testing::TempDir;

TEST(StatusFromSqliteTest, MapsResultCodes) {
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_BUSY), absl::StatusCode::kUnavailable);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_BUSY_SNAPSHOT), absl::StatusCode::kUnavailable);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_IOERR_FSYNC), absl::StatusCode::kUnavailable);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_FULL), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_TOOBIG), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_CONSTRAINT_UNIQUE), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_CONSTRAINT_PRIMARYKEY), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_CONSTRAINT_CHECK), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_CONSTRAINT_NOTNULL), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_CONSTRAINT_FOREIGNKEY),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_READONLY), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_NOTADB), absl::StatusCode::kDataLoss);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_CORRUPT), absl::StatusCode::kDataLoss);
  EXPECT_EQ(StatusCodeFromSqlite(SQLITE_ERROR), absl::StatusCode::kInternal);
  EXPECT_TRUE(StatusFromSqlite(SQLITE_DONE, "x", "y").ok());
  const absl::Status full = StatusFromSqlite(SQLITE_FULL, "writing", "database or disk is full");
  EXPECT_EQ(full.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(full.message().find("writing: database or disk is full"), absl::string_view::npos)
      << full;
}

class SqliteTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto db = Database::Open(dir_.File("t.db"), {});
    ASSERT_TRUE(db.ok()) << db.status();
    db_ = std::move(*db);
    ASSERT_TRUE(db_->Exec("CREATE TABLE t (id INTEGER PRIMARY KEY, i INTEGER, r REAL, s TEXT, "
                          "b BLOB, u TEXT UNIQUE)")
                    .ok());
  }
  int64_t Count() {
    auto count = db_->QueryInt64("SELECT COUNT(*) FROM t");
    EXPECT_TRUE(count.ok()) << count.status();
    return count.value_or(-1);
  }

  TempDir dir_;
  std::unique_ptr<Database> db_;
};

TEST_F(SqliteTest, TypedBindAndColumnRoundTrip) {
  const std::string text("a\0b", 3);
  const std::string blob("\x00\xff\x01", 3);
  auto insert = db_->Prepare("INSERT INTO t(i, r, s, b) VALUES (?, ?, ?, ?)");
  ASSERT_TRUE(insert.ok()) << insert.status();
  ASSERT_TRUE(insert->BindAll(std::numeric_limits<int64_t>::min(), 0.1, text, Blob{blob}).ok());
  ASSERT_TRUE(insert->Run().ok());
  auto select = db_->Prepare("SELECT i, r, s, b, u FROM t");
  ASSERT_TRUE(select.ok());
  auto row = select->Step();
  ASSERT_TRUE(row.ok() && *row);
  EXPECT_EQ(select->ColumnInt64(0), std::numeric_limits<int64_t>::min());
  EXPECT_EQ(select->ColumnDouble(1), 0.1);
  EXPECT_EQ(select->ColumnText(2), text);
  EXPECT_EQ(select->ColumnBlob(3), blob);
  EXPECT_TRUE(select->ColumnIsNull(4));
  row = select->Step();
  ASSERT_TRUE(row.ok());
  EXPECT_FALSE(*row);
}

TEST_F(SqliteTest, UnsignedAboveInt64MaxIsRefused) {
  auto insert = db_->Prepare("INSERT INTO t(i) VALUES (?)");
  ASSERT_TRUE(insert.ok());
  EXPECT_EQ(insert->Bind(1, std::numeric_limits<uint64_t>::max()).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(insert->Bind(7, int64_t{1}).code(), absl::StatusCode::kInternal);  // SQLITE_RANGE
}

TEST_F(SqliteTest, PrepareRefusesBadSql) {
  EXPECT_EQ(db_->Prepare("SELECT 1; SELECT 2").status().code(), absl::StatusCode::kInvalidArgument);
  const absl::Status syntax = db_->Prepare("SELEKT 1").status();
  EXPECT_EQ(syntax.code(), absl::StatusCode::kInternal);
  EXPECT_NE(syntax.message().find("syntax error"), absl::string_view::npos) << syntax;
}

TEST_F(SqliteTest, TransactionRollsBackUnlessCommitted) {
  {
    auto txn = Transaction::Begin(db_.get(), Transaction::Mode::kImmediate);
    ASSERT_TRUE(txn.ok()) << txn.status();
    ASSERT_TRUE(db_->Exec("INSERT INTO t(i) VALUES (1)").ok());
    EXPECT_TRUE(db_->InTransaction());
  }
  EXPECT_FALSE(db_->InTransaction());
  EXPECT_EQ(Count(), 0);
  {
    auto txn = Transaction::Begin(db_.get(), Transaction::Mode::kDeferred);
    ASSERT_TRUE(txn.ok());
    ASSERT_TRUE(db_->Exec("INSERT INTO t(i) VALUES (2)").ok());
    ASSERT_TRUE(txn->Commit().ok());
    EXPECT_EQ(txn->Commit().code(), absl::StatusCode::kFailedPrecondition);
  }
  EXPECT_EQ(Count(), 1);
}

TEST_F(SqliteTest, UniqueViolationIsAlreadyExistsWithSqliteMessage) {
  ASSERT_TRUE(db_->Exec("INSERT INTO t(u) VALUES ('x')").ok());
  auto insert = db_->Cached("INSERT INTO t(u) VALUES (?)");
  ASSERT_TRUE(insert.ok());
  ScopedReset reset(*insert);
  ASSERT_TRUE((*insert)->BindAll("x").ok());
  const absl::Status status = (*insert)->Run();
  EXPECT_EQ(status.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_NE(status.message().find("UNIQUE constraint failed: t.u"), absl::string_view::npos)
      << status;
  EXPECT_EQ(Count(), 1);
}

TEST_F(SqliteTest, CachedStatementIsReusedAndReset) {
  auto first = db_->Cached("INSERT INTO t(i) VALUES (?)");
  ASSERT_TRUE(first.ok());
  ASSERT_TRUE((*first)->BindAll(1).ok());
  ASSERT_TRUE((*first)->Run().ok());
  auto second = db_->Cached("INSERT INTO t(i) VALUES (?)");
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(*first, *second);
  ASSERT_TRUE((*second)->Run().ok());  // bindings were cleared: inserts NULL
  auto nulls = db_->QueryInt64("SELECT COUNT(*) FROM t WHERE i IS NULL");
  ASSERT_TRUE(nulls.ok());
  EXPECT_EQ(*nulls, 1);
  EXPECT_EQ(Count(), 2);
}

TEST_F(SqliteTest, SecondWriterGetsUnavailableWhenBusy) {
  ASSERT_TRUE(db_->Exec("PRAGMA journal_mode = WAL").ok());
  auto other = Database::Open(dir_.File("t.db"), {});
  ASSERT_TRUE(other.ok());
  ASSERT_TRUE((*other)->Exec("PRAGMA busy_timeout = 10").ok());
  auto txn = Transaction::Begin(db_.get(), Transaction::Mode::kImmediate);
  ASSERT_TRUE(txn.ok());
  const absl::Status busy =
      Transaction::Begin(other->get(), Transaction::Mode::kImmediate).status();
  EXPECT_EQ(busy.code(), absl::StatusCode::kUnavailable) << busy;
  EXPECT_NE(busy.message().find("database is locked"), absl::string_view::npos) << busy;
}

}  // namespace
}  // namespace hybridmap::storage
